"""The papermill batch runner: parameters injected, unchanged runs skipped,
the first failure named with its notebook and cell, sources untouched."""
from __future__ import annotations

import json
from pathlib import Path

import nbformat
import pytest

from riskpred import book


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
    with pytest.raises(book.NotebookFailed, match=r"b\.ipynb failed in the cell with execution count 3 \(assert scale < 5.*scale too large"):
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
    assert [run.output for run in plan[-2:]] == ["05_released_models.ipynb", "06_baseline_validation.ipynb"]
    assert all((book.NOTEBOOK_DIR / run.source).is_file() for run in plan)
    validation = plan[-1]
    assert "results_dir" in profile.parameters, "the profile's experiment folder exists under this name"
    assert profile.parameters_for(validation) == {}, "the chapter reads results/eth_ucy, not the experiment folder"
    assert book.declared_parameters(book.NOTEBOOK_DIR / validation.source) == {"results_dir", "released_dir"}
    toc = (book.REPO_ROOT / "_toc.yml").read_text()
    assert toc.index("notebooks/05_released_models") < toc.index("notebooks/06_baseline_validation")
