"""msc: motion and shape control of soft robots (Eldeeb, Zhang & Shabana 2021)."""

__version__ = "0.1.0"
