"""``riskpred preprocess``: a nuScenes-format dataroot (or the ETH/UCY folders)
-> scene arrays in DIR/scenes/*.npz and DIR/report.json."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from riskpred.data.cache import write_scene_set
from riskpred.data.config import eth_ucy_config, nuscenes_config


def register(subparsers) -> None:
    from riskpred.data.config import DERIVATIVE_MODES, DataConfig

    parser = subparsers.add_parser("preprocess", help="turn a dataset into scene arrays with a count report",
                                   description=__doc__.splitlines()[0])
    parser.add_argument("--dataroot", required=True, help="nuScenes dataroot (holding <version>/ and maps/), "
                        "or the eth_ucy folder with --eth-ucy")
    parser.add_argument("--version", default="v1.0-mini", help="nuScenes table folder, e.g. v1.0-trainval")
    parser.add_argument("--scenes", default="all", help="'all' or a split name (official lists or splits.json); "
                        "with --eth-ucy: train, val or test")
    parser.add_argument("--out", required=True, help="output folder (replaced atomically)")
    parser.add_argument("--derivative", choices=DERIVATIVE_MODES, default=DataConfig.derivative,
                        help="velocity/acceleration by central (published) or causal differences")
    parser.add_argument("--no-maps", action="store_true", help="skip map rasters (nuScenes)")
    parser.add_argument("--eth-ucy", metavar="SPLIT", default=None,
                        help="read ETH/UCY leave-one-out split SPLIT (eth, hotel, univ, zara1, zara2) instead")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.eth_ucy:
        from riskpred.data.eth_ucy import EthUcyReader

        reader, config = EthUcyReader(Path(args.dataroot), args.eth_ucy), eth_ucy_config(derivative=args.derivative)
        split = "train" if args.scenes == "all" else args.scenes
    else:
        from riskpred.data.nuscenes import NuScenesReader

        reader = NuScenesReader(Path(args.dataroot), args.version, with_maps=not args.no_maps)
        config, split = nuscenes_config(derivative=args.derivative), args.scenes
    scenes, report = reader.read(split, config, progress=not args.quiet)
    source = reader.source(split)
    if not scenes:
        raise ValueError(f"{args.dataroot}: no usable scene for --scenes {args.scenes} (dropped: {report['dropped']})")
    out = write_scene_set(args.out, scenes, report, config, source)
    summary = json.loads((out / "report.json").read_text())
    print(json.dumps({k: summary[k] for k in ("scenes", "agents", "stationary_vehicles", "dropped", "examples")}))
    return 0
