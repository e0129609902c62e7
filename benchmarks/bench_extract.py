"""Extraction + reconstruction time per megapixel photo (target: under 0.3 s/MP).

Usage: python benchmarks/bench_extract.py   (prints one line per sample set and the overall figure)
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from pipeline.extract import ExtractOptions, extract_folder, read_image
from pipeline.reconstruct import reconstruct

SAMPLES = Path(__file__).resolve().parents[1] / "sample_images"


def main() -> None:
    total_s = total_mp = 0.0
    for name in ("quarter_circle", "quarter_circle_jpeg", "tapered", "pneunet"):
        folder = SAMPLES / name
        camera = json.loads((folder / "camera.json").read_text())
        n_el = json.loads((folder / "ground_truth.json").read_text())["mesh"]["n_elements"]
        images = sorted(p for p in folder.iterdir() if p.name.startswith("frame_"))
        h, w = read_image(images[0]).shape[:2]
        mp = len(images) * h * w / 1e6
        best = float("inf")
        for _ in range(3):
            start = time.perf_counter()
            extraction = extract_folder(folder, ExtractOptions(scale_px_per_m=camera["px_per_m"]))
            t_extract = time.perf_counter() - start
            reconstruct(extraction.cloud, (n_el, extraction.length_m, extraction.height_m))
            elapsed = time.perf_counter() - start
            if elapsed < best:
                best, best_extract = elapsed, t_extract
        total_s += best
        total_mp += mp
        print(f"{name:20s} {len(images)} photos {w}x{h}  {best:.3f} s  (extract {best_extract:.3f} s, "
              f"{len(extraction.cloud.frame)} points)  {best / mp:.3f} s/MP")
    print(f"overall: {total_s / total_mp:.3f} s per megapixel (target < 0.3)")


if __name__ == "__main__":
    main()
