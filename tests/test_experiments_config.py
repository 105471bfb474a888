"""The evaluation protocol the paper's tables rest on, as the study's configuration fixes it."""
from riskpred.data.config import nuscenes_config
from riskpred.experiments.config import ExperimentConfig
from riskpred.report.slices import SliceConfig


def test_the_study_evaluates_at_one_to_four_seconds_as_trajectron():
    cfg = ExperimentConfig()
    assert cfg.horizons_s == (1.0, 2.0, 3.0, 4.0) == SliceConfig().horizons_s
    dt = nuscenes_config().dt
    assert dt == 0.5  # nuScenes keyframes at 2 Hz
    assert [int(round(h / dt)) for h in cfg.horizons_s] == [2, 4, 6, 8]  # steps, as ``evaluate`` takes them
    assert cfg.eval_horizon == cfg.eval_min_future == 8  # 4 s predicted, and known, for every test example
    assert (cfg.best_of, cfg.kde_samples) == (20, 2000)  # best of 20; KDE over 2000 samples
