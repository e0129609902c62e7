"""Command-line interface of msc (typer). Thin: parse, load, open recorders, call the pipeline."""
