"""The papermill batch runner: parameters injected, unchanged runs skipped,
the first failure named with its notebook and cell, sources untouched."""
from __future__ import annotations

import json
from pathlib import Path

import nbformat
import pytest

from riskpred.book import runner as book
from riskpred.risk.schemes import PAPER_SCHEMES


def _notebook(path: Path, body: str) -> None:
    nb = nbformat.v4.new_notebook()
    params = nbformat.v4.new_code_cell("scale = 1  # a plain literal\nlabel = 'x'")
    params.metadata["tags"] = ["parameters"]
    nb.cells = [params, nbformat.v4.new_code_cell(body)]
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nbformat.write(nb, path)


@pytest.fixture
def tiny_book(tmp_path: Path):
    src = tmp_path / "src"
    src.mkdir()
    _notebook(src / "a.ipynb", "print('value', scale * 21, label)")
    _notebook(src / "b.ipynb", "assert scale < 5, 'scale too large'\nprint('ok')")
    plan = (book.NotebookRun("a.ipynb", "a.ipynb"), book.NotebookRun("b.ipynb", "b_fixed.ipynb", {"label": "fixed"}))
    return src, tmp_path / "out", plan


def _outputs(path: Path) -> str:
    nb = nbformat.read(path, as_version=4)
    return "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []))


def test_runs_injects_and_skips(tiny_book):
    src, out, plan = tiny_book
    before = (src / "a.ipynb").read_bytes()
    profile = book.Profile("t", "", {"scale": 2, "unused": 1}, {"a": {"label": "from_profile"}})
    summary = book.execute_book(profile, out_dir=out, plan=plan, notebook_dir=src, log=lambda *_: None)
    assert [s[1] for s in summary] == ["ran", "ran"]
    assert "value 42 from_profile" in _outputs(out / "a.ipynb")
    assert (src / "a.ipynb").read_bytes() == before, "the source notebook must stay clean"
    # unchanged source and parameters: skipped
    again = book.execute_book(profile, out_dir=out, plan=plan, notebook_dir=src, log=lambda *_: None)
    assert [s[1] for s in again] == ["skipped", "skipped"]
    # a changed parameter re-runs only the notebooks that receive it
    changed = book.Profile("t", "", {"scale": 3}, {"a": {"label": "from_profile"}})
    third = book.execute_book(changed, out_dir=out, plan=plan, notebook_dir=src, log=lambda *_: None)
    assert [s[1] for s in third] == ["ran", "ran"]
    assert "value 63" in _outputs(out / "a.ipynb")
    state = json.loads((out / book.STATE_FILE).read_text())
    assert set(state) == {"a.ipynb", "b_fixed.ipynb"}


def test_stops_at_first_failure_naming_it(tiny_book):
    src, out, plan = tiny_book
    profile = book.Profile("t", "", {"scale": 9}, {})
    reversed_plan = (plan[1], plan[0])
    with pytest.raises(book.NotebookFailed,
                       match=r"b\.ipynb failed in the cell with execution count 3 "
                             r"\(assert scale < 5.*scale too large"):
        book.execute_book(profile, out_dir=out, plan=reversed_plan, notebook_dir=src, log=lambda *_: None)
    assert not (out / "b_fixed.ipynb").exists()
    assert (out / "b_fixed.failed.ipynb").exists()
    assert not (out / "a.ipynb").exists(), "nothing after the failing notebook runs"


def test_profiles_of_the_repo_load():
    names = book.available_profiles()
    assert {"quick", "ci", "mini", "paper"} <= set(names)
    for name in names:
        profile = book.load_profile(name)
        assert profile.name == name


def test_the_study_profiles_train_every_scheme_on_every_seed():
    for name in ("mini", "paper", "city"):
        profile = book.load_profile(name)
        runs = [run.fixed for run in book.book_plan(profile) if run.source == "03_experiment.ipynb"]
        assert sorted((r["scheme"], r["seed"]) for r in runs) == sorted(
            (scheme, seed) for scheme in PAPER_SCHEMES for seed in profile.baseline_seeds), name
    ci = [run.fixed for run in book.book_plan(book.load_profile("ci")) if run.source == "03_experiment.ipynb"]
    assert len(ci) == len(book.load_profile("ci").baseline_seeds) + len(PAPER_SCHEMES) - 1  # CI: the others once


def test_scheme_seeds_must_be_first_or_all(tmp_path):
    (tmp_path / "x.yaml").write_text("scheme_seeds: some\n")
    with pytest.raises(ValueError, match="scheme_seeds: expected first or all"):
        book.load_profile("x", tmp_path)


def test_unknown_profile_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown profile 'nope'"):
        book.load_profile("nope")


def test_a_run_without_shared_parameters_keeps_its_defaults(tiny_book):
    src, out, _ = tiny_book
    plan = (book.NotebookRun("a.ipynb", "a_own.ipynb", shared_parameters=False),)
    profile = book.Profile("t", "", {"scale": 3, "label": "shared"}, {"a_own": {"label": "own"}})
    assert profile.parameters_for(plan[0]) == {"label": "own"}
    book.execute_book(profile, out_dir=out, plan=plan, notebook_dir=src, log=lambda *_: None)
    assert "value 21 own" in _outputs(out / "a_own.ipynb"), "scale stays at the notebook's default 1"


def test_book_plan_ends_with_the_baseline_validation():
    profile = book.load_profile("quick")
    plan = book.book_plan(profile)
    assert [run.output for run in plan[-3:]] == ["04_results.ipynb", "07_quick_runs.ipynb",
                                                 "06_baseline_validation.ipynb"]
    outputs = [run.output for run in plan]  # the released models after the experiment runs, before the results
    assert outputs.index("05_released_models.ipynb") == outputs.index("04_results.ipynb") - 1
    assert all((book.NOTEBOOK_DIR / run.source).is_file() for run in plan)
    validation = plan[-1]
    assert "results_dir" in profile.parameters, "the profile's experiment folder exists under this name"
    assert profile.parameters_for(validation) == {}, "the chapter reads results/eth_ucy, not the experiment folder"
    assert book.declared_parameters(book.NOTEBOOK_DIR / validation.source) == {"results_dir", "released_dir"}
    toc = (book.REPO_ROOT / "_toc.yml").read_text()
    assert toc.index("notebooks/05_released_models") < toc.index("notebooks/06_baseline_validation")


def _stamp_notebook(path: Path, name: str, reads: tuple[str, ...] = (), fails: bool = False) -> None:
    """A notebook that checks the stamp files of the runs it reads exist, then writes its own."""
    body = "from pathlib import Path\n"
    body += "".join(f"assert Path({r!r}).is_file(), 'ran before {r}'\n" for r in reads)
    body += "import time; time.sleep(0.5)\n"
    body += "raise RuntimeError('broken on purpose')\n" if fails else f"Path({name!r}).write_text('done')\n"
    _notebook(path, body)


def test_parallel_execution_honours_after_and_matches_the_plan_order(tmp_path: Path):
    src, out = tmp_path / "src", tmp_path / "out"
    src.mkdir()
    _stamp_notebook(src / "first.ipynb", "first.stamp")
    _stamp_notebook(src / "left.ipynb", "left.stamp", reads=("first.stamp",))
    _stamp_notebook(src / "right.ipynb", "right.stamp", reads=("first.stamp",))
    _stamp_notebook(src / "last.ipynb", "last.stamp", reads=("left.stamp", "right.stamp"))
    plan = (book.NotebookRun("first.ipynb", "first.ipynb"),
            book.NotebookRun("left.ipynb", "left.ipynb", after=("first.ipynb",)),
            book.NotebookRun("right.ipynb", "right.ipynb", after=("first.ipynb",)),
            book.NotebookRun("last.ipynb", "last.ipynb", after=("left.ipynb", "right.ipynb")))
    started = []
    summary = book.execute_book(book.Profile("t", "", {}, {}), out_dir=out, plan=plan, notebook_dir=src,
                                log=lambda line: started.append(line.split("] ")[1].split(":")[0])
                                if "executing" in line else None, jobs=3)
    assert [s[:2] for s in summary] == [(run.output, "ran") for run in plan]
    assert started[0] == "first.ipynb" and started[-1] == "last.ipynb"
    assert all((out / f"{n}.stamp").is_file() for n in ("first", "left", "right", "last"))
    again = book.execute_book(book.Profile("t", "", {}, {}), out_dir=out, plan=plan, notebook_dir=src,
                              log=lambda *_: None, jobs=3)
    assert [s[1] for s in again] == ["skipped"] * 4


def test_parallel_failure_starts_nothing_that_needs_it(tmp_path: Path):
    src, out = tmp_path / "src", tmp_path / "out"
    src.mkdir()
    _stamp_notebook(src / "bad.ipynb", "bad.stamp", fails=True)
    _stamp_notebook(src / "beside.ipynb", "beside.stamp")
    _stamp_notebook(src / "after.ipynb", "after.stamp", reads=("bad.stamp",))
    plan = (book.NotebookRun("bad.ipynb", "bad.ipynb"), book.NotebookRun("beside.ipynb", "beside.ipynb"),
            book.NotebookRun("after.ipynb", "after.ipynb", after=("bad.ipynb",)))
    with pytest.raises(book.NotebookFailed, match=r"bad\.ipynb failed .*broken on purpose"):
        book.execute_book(book.Profile("t", "", {}, {}), out_dir=out, plan=plan, notebook_dir=src,
                          log=lambda *_: None, jobs=2)
    assert (out / "bad.failed.ipynb").exists() and not (out / "after.ipynb").exists()
    assert (out / "beside.ipynb").exists(), "a run already going when the failure came finishes"
    assert set(json.loads((out / book.STATE_FILE).read_text())) == {"beside.ipynb"}


def test_a_plan_whose_dependency_comes_later_is_refused(tiny_book):
    src, out, plan = tiny_book
    backwards = (book.NotebookRun("a.ipynb", "a.ipynb", after=("b_fixed.ipynb",)), plan[1])
    with pytest.raises(ValueError, match=r"a\.ipynb runs after \['b_fixed\.ipynb'\], which are not earlier"):
        book.execute_book(book.Profile("t", "", {}, {}), out_dir=out, plan=backwards, notebook_dir=src,
                          log=lambda *_: None, jobs=2)
    with pytest.raises(ValueError, match="jobs must be at least 1"):
        book.execute_book(book.Profile("t", "", {}, {}), out_dir=out, plan=plan, notebook_dir=src, jobs=0)


def test_the_book_plan_puts_each_notebook_after_what_it_reads():
    plan = book.book_plan(book.load_profile("ci"))
    book.check_plan_order(plan)
    after = {run.output: run.after for run in plan}
    experiments = {run.output for run in plan if run.source == "03_experiment.ipynb"}
    assert set(after["07_quick_runs.ipynb"]) == experiments
    assert after["04_results.ipynb"] == ("01_data_analysis.ipynb",)  # the committed study alone
    assert after["05_released_models.ipynb"] == ("03_experiment_baseline_seed0.ipynb",)
    assert all(after[name] == ("01_data_analysis.ipynb",) for name in experiments)


def test_the_nbval_groups_keep_each_notebook_with_the_runs_it_reads():
    """conftest.py (the repository's) hands the 03-05 chain to one xdist worker, in file-name order;
    every dependency of the plan except the scene cache that 01 fills must lie inside it,
    and sort before its reader."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("root_conftest", book.REPO_ROOT / "conftest.py")
    root_conftest = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(root_conftest)
    EXPERIMENT_CHAIN = root_conftest.EXPERIMENT_CHAIN
    plan = book.book_plan(book.load_profile("ci"))
    chain = sorted(run.output for run in plan if run.output.startswith(EXPERIMENT_CHAIN))
    for run in plan:
        reads = [name for name in run.after if name != "01_data_analysis.ipynb"]
        if reads:
            assert run.output in chain, run.output
            assert all(name in chain and chain.index(name) < chain.index(run.output) for name in reads), run.output


def _ordinal(n: int) -> str:
    """English ordinal as the README writes it: 1st, 2nd, 3rd, 4th, 11th-13th, 21st, ..."""
    suffix = "th" if 11 <= n % 100 <= 13 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{suffix}"


@pytest.mark.parametrize("name", ["quick", "ci"])
def test_readme_profile_table_states_each_reduced_profiles_strides_and_epochs(name):
    """The README's profile table is what a user reads: it must say the epochs and strides the yaml sets."""
    row = next((line for line in (book.REPO_ROOT / "README.md").read_text().splitlines()
                if line.startswith(f"| `{name}`")), None)
    assert row is not None, f"README.md: no row for profile {name!r} in the profile table"
    params = book.load_profile(name).parameters
    epochs = params["epochs"]
    assert f"{epochs} epoch{'s' if epochs != 1 else ''} on" in row, f"README.md `{name}` row: epochs {epochs}"
    assert f"every {_ordinal(params['train_stride'])} timestep" in row, f"README.md `{name}` row: train_stride"
    assert f"every {_ordinal(params['eval_stride'])} test timestep" in row, f"README.md `{name}` row: eval_stride"


def test_ordinal_suffixes():
    assert [_ordinal(n) for n in (1, 2, 3, 4, 11, 12, 13, 21, 22, 24, 101, 111)] == \
        ["1st", "2nd", "3rd", "4th", "11th", "12th", "13th", "21st", "22nd", "24th", "101st", "111th"]


@pytest.mark.parametrize("notebook", sorted(book.NOTEBOOK_DIR.glob("*.ipynb")), ids=lambda p: p.name)
def test_every_cell_of_a_source_notebook_has_its_own_id(notebook):
    """nbformat 4.5 cells carry ids; without them papermill warns on every execution and nbformat will refuse."""
    ids = [cell.get("id") for cell in json.loads(notebook.read_text())["cells"]]
    assert all(ids) and len(set(ids)) == len(ids), f"{notebook.name}: cells without an id or with a repeated one"
