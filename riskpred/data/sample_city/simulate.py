"""Run SUMO on one location and read its floating-car data at 2 Hz."""
from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pandas as pd

from .config import KEYFRAME_HZ, SampleCityConfig
from .network import resolve_binary

FCD_COLUMNS = {"timestep_time": "time", "vehicle_id": "id", "vehicle_x": "x", "vehicle_y": "y",
               "vehicle_angle": "angle", "vehicle_type": "type", "vehicle_speed": "speed",
               "vehicle_lane": "lane", "vehicle_edge": "edge"}


def sumo_version(binary: str = "sumo") -> str:
    """The version line of the SUMO binary, e.g. 'Eclipse SUMO sumo 1.28.0'."""
    out = subprocess.run([resolve_binary(binary), "--version"], capture_output=True, text=True)
    return out.stdout.splitlines()[0].strip() if out.stdout else "unknown"


def run_sumo(cfg: SampleCityConfig, end_s: float, net: Path, routes: Path, seed: int, fcd: Path) -> None:
    """Simulate ``end_s`` seconds; fcd CSV (no timestamped header) at 2 Hz."""
    cmd = [resolve_binary(cfg.sumo_binary), "--net-file", str(net), "--route-files", str(routes),
           "--fcd-output", str(fcd), "--device.fcd.period", str(1.0 / KEYFRAME_HZ),
           "--step-length", str(cfg.step_length_s), "--end", str(end_s),
           "--seed", str(seed), "--pedestrian.model", "striping",
           "--lanechange.duration", str(cfg.lane_change_duration_s),
           "--ignore-route-errors", "true", "--time-to-teleport", "60",
           "--collision.action", "warn", "--no-step-log", "true", "--no-warnings", "true",
           "--duration-log.disable", "true"]
    result = subprocess.run(cmd, capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f"sumo failed on {net.name}: {result.stderr.strip()[-500:]}")


def read_fcd(fcd: Path, begin_s: float) -> pd.DataFrame:
    """FCD rows from ``begin_s`` on: frame (int, 2 Hz ticks), id, type, x, y (front
    bumper, m), angle (deg clockwise from north), speed (m/s), lane, edge."""
    if not fcd.is_file():
        raise FileNotFoundError(f"{fcd}: SUMO wrote no fcd output")
    df = pd.read_csv(fcd, sep=";", usecols=list(FCD_COLUMNS),
                     dtype={"vehicle_lane": str, "vehicle_edge": str, "vehicle_id": str,
                            "vehicle_type": str}).rename(columns=FCD_COLUMNS)
    df["frame"] = np.rint(df["time"].to_numpy() * KEYFRAME_HZ).astype(np.int64)
    df = df[df["time"] >= begin_s - 1e-6].drop(columns="time")
    df["lane"] = df["lane"].fillna("")
    df["edge"] = df["edge"].fillna("")
    return df.reset_index(drop=True)
