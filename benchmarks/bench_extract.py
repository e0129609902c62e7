"""Extraction + reconstruction time per megapixel for 0.3, 2 and 12 MP photos.

Usage: python benchmarks/bench_extract.py   (one line per set and size class; the 12 MP photos are rendered
into a temporary folder first, which takes about 10 s and is not timed)

0.3 MP: the bundled sets (640x480); 2 MP: the hard case ``stretched`` (1600x1200); 12 MP: 4000x3000 from
``sample_images/render_hard.render_twelve_megapixels``. Each set's best of three runs.
"""

from __future__ import annotations

import importlib.util
import json
import tempfile
import time
from pathlib import Path

from msc.pipeline.extract import ExtractOptions, extract_folder, read_image
from msc.pipeline.reconstruct import reconstruct

SAMPLES = Path(__file__).resolve().parents[1] / "sample_images"


def _render_hard():
    spec = importlib.util.spec_from_file_location("msc_render_hard", SAMPLES / "render_hard.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def time_set(folder: Path, repeats: int = 3) -> tuple[float, float, int]:
    """(best seconds, megapixels, photos) for extraction plus reconstruction of one set."""
    camera = json.loads((folder / "camera.json").read_text())
    n_el = json.loads((folder / "ground_truth.json").read_text())["mesh"]["n_elements"]
    images = sorted(p for p in folder.iterdir() if p.name.startswith("frame_"))
    h, w = read_image(images[0]).shape[:2]
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        extraction = extract_folder(folder, ExtractOptions(scale_px_per_m=camera["px_per_m"]))
        reconstruct(extraction.cloud, (n_el, extraction.length_m, extraction.height_m))
        best = min(best, time.perf_counter() - start)
    return best, len(images) * h * w / 1e6, len(images)


def main() -> None:
    classes: dict[str, list[tuple[float, float]]] = {"0.3 MP": [], "2 MP": [], "12 MP": []}
    sets = [("0.3 MP", SAMPLES / name) for name in ("quarter_circle", "quarter_circle_jpeg", "tapered", "pneunet")]
    sets.append(("2 MP", SAMPLES / "hard_cases" / "stretched"))
    with tempfile.TemporaryDirectory() as tmp:
        sets.append(("12 MP", _render_hard().render_twelve_megapixels(Path(tmp) / "mp12")))
        for size, folder in sets:
            seconds, mp, photos = time_set(folder, repeats=3 if size != "12 MP" else 2)
            classes[size].append((seconds, mp))
            print(f"{size:7s} {folder.name:20s} {photos} photos  {seconds:.3f} s  {seconds / photos:.3f} s/photo  "
                  f"{seconds / mp:.3f} s/MP")
    for size, rows in classes.items():
        seconds, mp = sum(r[0] for r in rows), sum(r[1] for r in rows)
        print(f"{size}: {seconds / mp:.3f} s per megapixel")


if __name__ == "__main__":
    main()
