"""Reading the scene cache: map rasters as packed bits against plain bytes, in one command.

Every notebook process and every ``riskpred`` command that trains or
evaluates reads the scene sets of its splits from the cache
(``data.cache.read_scene_set``: one compressed npz per scene). On the sample
city most of that time is the two map rasters of each scene (uint8 0/255).
This bench writes the sample city's scenes (train and test splits, as the
experiments read them) twice into a temporary folder -- as ``save_scene``
writes them (0/255 rasters as packed bits) and with ``pack_maps=False``
(the rasters' bytes, zlib-compressed) -- then reads each copy back
``--repeats`` times, alternating, and prints min / median / max seconds per
encoding, the ratio of the medians and the bytes on disk. Both copies are in
the page cache when read, so this is decoding time, not disk time.

    .venv/bin/python bench/bench_scene_cache.py [--repeats 5]

Needs the sample city (``make sample``).
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()

    from riskpred.data.scenes import load_scene, save_scene
    from riskpred.experiments.data import load_experiment_data

    data = load_experiment_data()
    scenes = [*data.train_scenes, *data.test_scenes]
    times: dict[str, list[float]] = {"packed bits": [], "plain bytes": []}
    sizes = {}
    with tempfile.TemporaryDirectory() as tmp:
        files = {}
        for name, pack in (("packed bits", True), ("plain bytes", False)):
            folder = Path(tmp) / name.replace(" ", "_")
            folder.mkdir()
            files[name] = [folder / f"{k:05d}.npz" for k in range(len(scenes))]
            for scene, path in zip(scenes, files[name]):
                save_scene(scene, path, pack_maps=pack)
            sizes[name] = sum(path.stat().st_size for path in files[name])
        for _ in range(args.repeats):
            for name in times:
                start = time.perf_counter()
                back = [load_scene(path) for path in files[name]]
                times[name].append(time.perf_counter() - start)
                for again, scene in zip(back, scenes):  # both encodings read back the rasters written
                    assert np.array_equal(again.map_vehicle, scene.map_vehicle), f"{name}: {scene.name}"
                    assert np.array_equal(again.map_pedestrian, scene.map_pedestrian), f"{name}: {scene.name}"

    print(f"sample city, {len(scenes)} scenes (train + test), {args.repeats} repeats, alternating")
    print("| encoding     |   min s | median s |   max s | on disk MB |")
    print("|--------------|---------|----------|---------|------------|")
    for name, t in times.items():
        print(f"| {name:12s} | {min(t):7.2f} | {statistics.median(t):8.2f} | {max(t):7.2f} | "
              f"{sizes[name] / 1e6:10.1f} |")
    ratio = statistics.median(times["plain bytes"]) / statistics.median(times["packed bits"])
    print(f"packed bits read {ratio:.2f}x faster than plain bytes (ratio of the medians)")


if __name__ == "__main__":
    main()
