"""Two builds of one sample-city folder at once: the second waits for the
first's lock, then reuses its build; no lock or temp file is left beside it."""
from __future__ import annotations

import threading
import time

from test_sample_city import tiny_config

from riskpred.data.sample_city import build as build_module
from riskpred.data.sample_city import build_sample_city
from riskpred.runtime.locks import exclusive


def test_a_second_build_of_the_same_folder_waits_and_reuses_the_first(tmp_path, monkeypatch):
    real, started, calls = build_module._build_into, threading.Event(), []

    def slow_build(*args, **kwargs):
        calls.append(args[0])
        started.set()
        time.sleep(0.5)  # the second build arrives while this one runs
        return real(*args, **kwargs)

    monkeypatch.setattr(build_module, "_build_into", slow_build)
    results = {}

    def build(name):
        results[name] = build_sample_city(tmp_path / "city", seed=0, config=tiny_config())

    first = threading.Thread(target=build, args=("first",))
    first.start()
    assert started.wait(60)
    second = threading.Thread(target=build, args=("second",))
    second.start()
    first.join(120)
    second.join(120)
    assert len(calls) == 1  # one build
    assert results["first"]["reused"] is False and results["second"]["reused"] is True
    assert results["second"]["dataroot"] == results["first"]["dataroot"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["city"]


def test_the_lock_waits_for_its_holder_and_leaves_no_file(tmp_path):
    lock, order = tmp_path / ".out.lock", []

    def hold(name, seconds):
        with exclusive(lock):
            order.append(f"{name} in")
            time.sleep(seconds)
            order.append(f"{name} out")

    first = threading.Thread(target=hold, args=("a", 0.3))
    first.start()
    time.sleep(0.1)
    waiters = [threading.Thread(target=hold, args=(name, 0.05)) for name in ("b", "c")]
    for thread in waiters:
        thread.start()
    for thread in [first, *waiters]:
        thread.join(10)
    assert order[:2] == ["a in", "a out"]
    assert all(order[k].endswith(" in") and order[k + 1] == order[k].replace(" in", " out") for k in (2, 4))
    assert not lock.exists()
