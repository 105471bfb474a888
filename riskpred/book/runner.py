"""Execute the book's notebooks with papermill under a named parameter profile.

The sources in ``notebooks/`` are never written to: executed copies land in
``book/notebooks/`` (or ``--out``), where ``jupyter-book build book/`` finds
them. A profile (``notebooks/profiles/<name>.yaml``) holds plain parameter
values: ``parameters`` go to every notebook that declares them in its
``parameters`` cell (except the runs of the plan marked
``shared_parameters=False``, which take only their own), ``notebooks.<stem>``
override them for one notebook.

A run is skipped when the source notebook, its resolved parameters and the
riskpred package sources are unchanged since its last successful execution
(recorded in ``<out>/.runner_state.json``), so a re-run after a failure
restarts at the failing notebook. ``--jobs N`` runs up to N notebooks at
once, each as soon as the notebooks it reads have finished.
"""
from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from riskpred.book.layout import lay_out
from riskpred.risk.schemes import PAPER_SCHEMES
from riskpred.runtime.paths import REPO_ROOT, atomic_write_json

NOTEBOOK_DIR = REPO_ROOT / "notebooks"
PROFILE_DIR = NOTEBOOK_DIR / "profiles"
DEFAULT_OUT = REPO_ROOT / "book" / "notebooks"
STATE_FILE = ".runner_state.json"


@dataclass(frozen=True)
class NotebookRun:
    """One papermill execution: a source notebook, the name of its executed
    copy, and parameters fixed by the book plan (e.g. the weight scheme).
    ``shared_parameters=False``: the profile's ``parameters`` are not passed,
    only its ``notebooks.<stem>`` entry and ``fixed`` (for a notebook whose
    parameter names mean something else there, e.g. ``results_dir``). ``after``: the
    outputs of runs that must have finished first (what it reads; a parallel
    execution starts it only then)."""

    source: str
    output: str
    fixed: dict[str, Any] = field(default_factory=dict)
    shared_parameters: bool = True
    after: tuple[str, ...] = ()




@dataclass(frozen=True)
class Profile:
    name: str
    description: str
    parameters: dict[str, Any]
    notebooks: dict[str, dict[str, Any]]
    baseline_seeds: tuple[int, ...] = (0, 1, 2)  # the baseline is trained once per seed (seed spread)
    scheme_seeds: str = "first"  # the other schemes: "first" seed only (quick, ci) or "all" of baseline_seeds

    def parameters_for(self, run: NotebookRun) -> dict[str, Any]:
        stem = Path(run.output).stem
        resolved = dict(self.parameters) if run.shared_parameters else {}
        resolved.update(self.notebooks.get(Path(run.source).stem, {}))
        resolved.update(self.notebooks.get(stem, {}))
        resolved.update(run.fixed)
        return resolved


def book_plan(profile: Profile) -> tuple[NotebookRun, ...]:
    """The book in execution order: data analysis, heatmaps, the experiment
    notebook once per scheme and seed (the baseline once per seed of the
    profile, the other schemes with the first seed or, with ``scheme_seeds:
    all``, with every seed too), the released models, the study's results,
    the tables and figures of the quick runs, and last
    the ETH/UCY baseline validation, which reads committed result files and
    so takes none of the profile's shared parameters (its ``results_dir`` is
    not the profile's experiment folder).

    Under ``--jobs`` a free worker takes the first run of the plan whose
    dependencies are done. The released models come after every experiment
    run in the plan although they need only the first: started after them, they
    run beside the final experiment run and the study's results, which
    read committed files alone.

    Dependencies: the data analysis goes first (it fills the scene cache that
    every later notebook reads), the quick runs' page reads every experiment
    run, the released models the first baseline run."""
    first = profile.baseline_seeds[0]
    analysis = "01_data_analysis.ipynb"
    runs = [NotebookRun(analysis, analysis),
            NotebookRun("02_risk_heatmap.ipynb", "02_risk_heatmap.ipynb", after=(analysis,))]
    for seed in profile.baseline_seeds:
        runs.append(NotebookRun("03_experiment.ipynb", f"03_experiment_baseline_seed{seed}.ipynb",
                                {"scheme": "baseline", "seed": seed}, after=(analysis,)))
    for scheme in PAPER_SCHEMES[1:]:
        stem = f"03_experiment_{scheme.replace('+', '_plus_')}"
        if profile.scheme_seeds == "all":
            runs += [NotebookRun("03_experiment.ipynb", f"{stem}_seed{seed}.ipynb", {"scheme": scheme, "seed": seed},
                                 after=(analysis,)) for seed in profile.baseline_seeds]
        else:
            runs.append(NotebookRun("03_experiment.ipynb", f"{stem}.ipynb", {"scheme": scheme, "seed": first},
                                    after=(analysis,)))
    experiments = tuple(run.output for run in runs if run.source == "03_experiment.ipynb")
    runs.append(NotebookRun("05_released_models.ipynb", "05_released_models.ipynb",
                            after=(f"03_experiment_baseline_seed{first}.ipynb",)))
    runs.append(NotebookRun("04_results.ipynb", "04_results.ipynb", after=(analysis,)))
    runs.append(NotebookRun("07_quick_runs.ipynb", "07_quick_runs.ipynb", after=experiments))
    runs.append(NotebookRun("06_baseline_validation.ipynb", "06_baseline_validation.ipynb", shared_parameters=False))
    return tuple(runs)


def check_plan_order(plan: tuple[NotebookRun, ...]) -> None:
    """Every ``after`` names a run earlier in the plan, so the plan's order is
    itself a valid sequential execution."""
    seen: set[str] = set()
    for run in plan:
        missing = [name for name in run.after if name not in seen]
        if missing:
            raise ValueError(f"book plan: {run.output} runs after {missing}, which are not earlier in the plan")
        seen.add(run.output)


def available_profiles(profile_dir: Path = PROFILE_DIR) -> list[str]:
    return sorted(p.stem for p in profile_dir.glob("*.yaml"))


def load_profile(name: str, profile_dir: Path = PROFILE_DIR) -> Profile:
    path = profile_dir / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(f"unknown profile {name!r}: no {path}; available: {available_profiles(profile_dir)}")
    with open(path) as handle:
        raw = yaml.safe_load(handle) or {}
    unknown = set(raw) - {"description", "parameters", "notebooks", "baseline_seeds", "scheme_seeds"}
    if unknown:
        raise ValueError(f"{path}: unknown top-level keys {sorted(unknown)}; "
                         "expected description, parameters, notebooks, baseline_seeds, scheme_seeds")
    scheme_seeds = str(raw.get("scheme_seeds", "first"))
    if scheme_seeds not in ("first", "all"):
        raise ValueError(f"{path}: scheme_seeds: expected first or all, got {scheme_seeds!r}")
    seeds = tuple(int(s) for s in raw.get("baseline_seeds", (0, 1, 2)))
    if not seeds:
        raise ValueError(f"{path}: baseline_seeds must name at least one seed")
    parameters = raw.get("parameters") or {}
    notebooks = raw.get("notebooks") or {}
    if not isinstance(parameters, dict) or not isinstance(notebooks, dict):
        raise ValueError(f"{path}: 'parameters' and 'notebooks' must be mappings")
    return Profile(name, str(raw.get("description", "")), dict(parameters),
                   {k: dict(v or {}) for k, v in notebooks.items()}, seeds, scheme_seeds)


def declared_parameters(notebook: Path) -> set[str]:
    """Names assigned in the notebook's ``parameters`` cell."""
    import papermill

    return set(papermill.inspect_notebook(str(notebook)).keys())


def _package_digest() -> str:
    digest = hashlib.sha256()
    for path in sorted((REPO_ROOT / "riskpred").rglob("*.py")):
        digest.update(str(path.relative_to(REPO_ROOT)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def run_key(source: Path, parameters: dict[str, Any], package_digest: str) -> str:
    digest = hashlib.sha256(source.read_bytes())
    digest.update(json.dumps(parameters, sort_keys=True, default=str).encode())
    digest.update(package_digest.encode())
    return digest.hexdigest()


def _read_state(out_dir: Path) -> dict[str, str]:
    path = out_dir / STATE_FILE
    if not path.is_file():
        return {}
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError:
        return {}


def _write_state(out_dir: Path, state: dict[str, str]) -> None:
    atomic_write_json(out_dir / STATE_FILE, state)


class NotebookFailed(RuntimeError):
    """A notebook of the plan raised; names the notebook and the failing cell."""


@dataclass(frozen=True)
class _Pending:
    """One run of the plan, resolved: what to execute, where, and its state key."""

    label: str
    run: NotebookRun
    source: Path
    target: Path
    parameters: dict[str, Any]
    key: str


def _execute_one(item: _Pending, out_dir: Path, progress: bool) -> float:
    """Execute one notebook into ``<output>.running.ipynb``, then rename it into
    place; on a failing cell keep it as ``<output>.failed.ipynb`` and raise
    NotebookFailed. Returns the seconds it took."""
    import papermill
    from papermill.exceptions import PapermillExecutionError

    started = time.perf_counter()
    partial = item.target.with_name(item.target.stem + ".running.ipynb")
    try:
        papermill.execute_notebook(
            str(item.source), str(partial), parameters=item.parameters, cwd=str(out_dir),
            kernel_name="python3", progress_bar=progress,
        )
    except BaseException as error:
        if not isinstance(error, PapermillExecutionError):
            partial.unlink(missing_ok=True)
            raise
        failed = item.target.with_name(item.target.stem + ".failed.ipynb")
        if partial.exists():
            partial.replace(failed)
        first_line = (error.source or "").strip().splitlines()[:1]
        raise NotebookFailed(
            f"{item.run.source} failed in the cell with execution count {error.exec_count} "
            f"({first_line[0] if first_line else ''!s}): "
            f"{error.ename}: {error.evalue}; executed copy kept at {failed}"
        ) from None
    lay_out(partial, item.source, item.target.stem)
    partial.replace(item.target)
    return time.perf_counter() - started


def execute_book(
    profile: Profile,
    out_dir: Path = DEFAULT_OUT,
    plan: tuple[NotebookRun, ...] | None = None,
    notebook_dir: Path = NOTEBOOK_DIR,
    force: bool = False,
    extra_parameters: dict[str, Any] | None = None,
    log=print,
    jobs: int = 1,
) -> list[tuple[str, str, float]]:
    """Run every notebook of ``plan``; stop at the first failure.

    ``jobs`` > 1 executes up to that many notebooks at once (each in its own
    kernel), a run starting once the runs it is ``after`` have finished; a
    failure lets the running ones finish and starts no other. Returns
    (output name, "ran" | "skipped", seconds) per notebook, in plan order.
    """
    if jobs < 1:
        raise ValueError(f"jobs must be at least 1, got {jobs}")
    plan = book_plan(profile) if plan is None else plan
    check_plan_order(plan)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    state = {} if force else _read_state(out_dir)
    package_digest = _package_digest()
    results: dict[str, tuple[str, str, float]] = {}
    pending: list[_Pending] = []
    for index, run in enumerate(plan, start=1):
        source = notebook_dir / run.source
        if not source.is_file():
            raise FileNotFoundError(f"book plan names {source}, which does not exist")
        wanted = profile.parameters_for(run)
        wanted.update(extra_parameters or {})
        declared = declared_parameters(source)
        parameters = {k: v for k, v in wanted.items() if k in declared}
        key = run_key(source, parameters, package_digest)
        target = out_dir / run.output
        label = f"[{index}/{len(plan)}] {run.output}"
        if state.get(run.output) == key and target.is_file():
            log(f"{label}: unchanged since its last successful run, skipped")
            results[run.output] = (run.output, "skipped", 0.0)
            continue
        pending.append(_Pending(label, run, source, target, parameters, key))

    def start(item: _Pending) -> None:
        log(f"{item.label}: executing {item.run.source} with {json.dumps(item.parameters, sort_keys=True)}")

    def finish(item: _Pending, outcome) -> None:
        """Record a run's outcome in the state file (main thread only)."""
        if isinstance(outcome, BaseException):
            state.pop(item.run.output, None)
            _write_state(out_dir, state)
            return
        state[item.run.output] = item.key
        _write_state(out_dir, state)
        results[item.run.output] = (item.run.output, "ran", outcome)
        log(f"{item.label}: done in {outcome:.1f} s")

    if jobs == 1:
        for item in pending:
            start(item)
            try:
                elapsed = _execute_one(item, out_dir, progress=True)
            except NotebookFailed as failure:
                finish(item, failure)
                raise
            finish(item, elapsed)
    else:
        _execute_parallel(pending, out_dir, jobs, start, finish)
    return [results[run.output] for run in plan if run.output in results]


def _execute_parallel(pending: list[_Pending], out_dir: Path, jobs: int, start, finish) -> None:
    """Up to ``jobs`` notebooks at once, each once its ``after`` runs are done
    (skipped runs count as done). Progress bars are off: they would interleave."""
    from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait

    waiting = list(pending)
    unfinished = {item.run.output for item in pending}
    running: dict = {}
    failure: BaseException | None = None
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        while True:
            if failure is None:
                for item in list(waiting):
                    if len(running) >= jobs:
                        break
                    if not unfinished.intersection(item.run.after):
                        waiting.remove(item)
                        start(item)
                        running[pool.submit(_execute_one, item, out_dir, False)] = item
            if not running:
                break
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in done:
                item = running.pop(future)
                error = future.exception()
                if error is not None:
                    finish(item, error)
                    failure = failure or error
                else:
                    finish(item, future.result())
                    unfinished.discard(item.run.output)
    if failure is not None:
        raise failure


RUN_RECORD_KEYS = ("input_path", "output_path", "start_time", "end_time", "duration", "environment_variables")


def strip_run_records(out_dir: Path) -> list[Path]:
    """Make the executed notebooks in ``out_dir`` references to commit: drop what
    records one run rather than the notebook (papermill's input and output paths,
    start and end times and durations, each cell's execution timestamps) and the
    runner's state file; the outputs, the parameters and the execution counts stay.
    Returns the notebooks rewritten."""
    import nbformat

    out_dir = Path(out_dir)
    written = []
    for path in sorted(out_dir.glob("*.ipynb")):
        notebook = nbformat.read(path, as_version=4)
        record = notebook.metadata.get("papermill", {})
        for key in RUN_RECORD_KEYS:
            record.pop(key, None)
        for cell in notebook.cells:
            cell.metadata.pop("execution", None)
            cell.metadata.pop("papermill", None)
        nbformat.write(notebook, path)
        written.append(path)
    (out_dir / STATE_FILE).unlink(missing_ok=True)
    return written


def preflight(parameters: dict[str, Any]) -> None:
    """Check, before the first notebook runs, what would otherwise fail deep in a
    chapter: the torch device, and for a given dataroot that it opens through
    the devkit with its version and that each split named (or the version's
    default) has scenes in it. Raises ValueError / FileNotFoundError with one
    line naming the split or path and the option to pass; the embedded sample
    city (no dataroot) is built by the first chapter and needs no check."""
    from riskpred.experiments.data import checked_splits, dataset_location
    from riskpred.runtime.devices import check_device

    check_device(str(parameters.get("device", "cpu")))
    if not parameters.get("dataroot"):
        return
    root, version = dataset_location(parameters["dataroot"], parameters.get("version", "v1.0-sumo"))
    checked_splits(root, version, parameters.get("train_split"), parameters.get("test_split"))


def resolve_out_dir(out: str | None) -> Path:
    return Path(out).resolve() if out else DEFAULT_OUT


def environment_defaults() -> dict[str, Any]:
    """Parameters taken from the environment: a dataroot given once for all notebooks."""
    extra: dict[str, Any] = {}
    if os.environ.get("RISKPRED_DATAROOT"):
        extra["dataroot"] = os.environ["RISKPRED_DATAROOT"]
    return extra
