"""The committed nbval references are executions of today's notebooks under the ci profile.

``make test`` runs ``pytest --nbval`` over ``tests/nbval_reference/``: nbval
re-executes each committed notebook and compares every output with the
committed one, so a changed number fails. That only checks today's code if the
reference holds today's cells and parameters; these tests make sure it does
(``make nbval-reference`` rewrites the references after a deliberate change).
"""
from __future__ import annotations

import ast

import nbformat
import pytest

from riskpred.book import runner as book

REFERENCE_DIR = book.REPO_ROOT / "tests" / "nbval_reference"
PLAN = book.book_plan(book.load_profile("ci"))


def _code_cells(notebook) -> list[str]:
    return [c.source for c in notebook.cells
            if c.cell_type == "code" and "injected-parameters" not in c.metadata.get("tags", [])]


def _injected(notebook) -> dict:
    cells = [c for c in notebook.cells if "injected-parameters" in c.metadata.get("tags", [])]
    if not cells:
        return {}
    tree = ast.parse(cells[0].source)
    return {node.targets[0].id: ast.literal_eval(node.value) for node in tree.body if isinstance(node, ast.Assign)}


def test_every_run_of_the_ci_book_has_a_reference_and_nothing_else_is_there():
    expected = {run.output for run in PLAN}
    present = {p.name for p in REFERENCE_DIR.glob("*.ipynb")}
    assert present == expected, f"run `make nbval-reference`: missing {expected - present}, stale {present - expected}"


@pytest.mark.parametrize("run", PLAN, ids=[run.output for run in PLAN])
def test_a_reference_holds_the_notebooks_cells_and_the_ci_parameters(run):
    reference = nbformat.read(REFERENCE_DIR / run.output, as_version=4)
    source = nbformat.read(book.NOTEBOOK_DIR / run.source, as_version=4)
    assert _code_cells(reference) == _code_cells(source), \
        f"{run.output} is older than {run.source}: run `make nbval-reference`"
    declared = book.declared_parameters(book.NOTEBOOK_DIR / run.source)
    wanted = {k: v for k, v in book.load_profile("ci").parameters_for(run).items() if k in declared}
    assert _injected(reference) == wanted, f"{run.output}: parameters differ from the ci profile's"
    executed = [c for c in reference.cells if c.cell_type == "code" and c.source.strip()]
    assert all(c.get("execution_count") for c in executed), f"{run.output} is not fully executed"
    assert not any(o.get("output_type") == "error" for c in executed for o in c.get("outputs", []))


@pytest.mark.parametrize("run", PLAN, ids=[run.output for run in PLAN])
def test_a_reference_records_no_run_of_a_machine(run):
    """No paths of the machine that wrote it, no times of the run (``riskpred book --reference``)."""
    text = (REFERENCE_DIR / run.output).read_text()
    reference = nbformat.reads(text, as_version=4)
    assert not set(reference.metadata.get("papermill", {})) & set(book.RUN_RECORD_KEYS)
    assert not any("execution" in c.metadata or "papermill" in c.metadata for c in reference.cells)
    assert str(book.REPO_ROOT) not in text


def test_strip_run_records_keeps_outputs_and_parameters(tmp_path):
    notebook = nbformat.v4.new_notebook(metadata={"papermill": {"input_path": "/x/a.ipynb", "duration": 1.0,
                                                                "parameters": {"seed": 1}}})
    cell = nbformat.v4.new_code_cell("1 + 1", execution_count=1, outputs=[nbformat.v4.new_output(
        "execute_result", {"text/plain": "2"}, execution_count=1)])
    cell.metadata.update({"execution": {"iopub.status.idle": "2026-01-01T00:00:00Z"}, "papermill": {"duration": 0.1},
                          "tags": ["keep"]})
    notebook.cells.append(cell)
    nbformat.write(notebook, tmp_path / "a.ipynb")
    (tmp_path / book.STATE_FILE).write_text("{}")
    assert book.strip_run_records(tmp_path) == [tmp_path / "a.ipynb"]
    stripped = nbformat.read(tmp_path / "a.ipynb", as_version=4)
    assert stripped.metadata.papermill == {"parameters": {"seed": 1}}
    assert stripped.cells[0].metadata == {"tags": ["keep"]} and stripped.cells[0].outputs[0].data["text/plain"] == "2"
    assert not (tmp_path / book.STATE_FILE).exists()
