"""The embedded sample dataset: a small city simulated with Eclipse SUMO and
exported in the nuScenes schema (loadable by nuscenes-devkit 1.2.0)."""
from .build import build_sample_city
from .config import LocationConfig, SampleCityConfig

__all__ = ["build_sample_city", "SampleCityConfig", "LocationConfig"]
