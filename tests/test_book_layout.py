"""The book layout of an executed notebook: parameter cells hidden, one table of the values, unique figure names."""
from __future__ import annotations

import nbformat

from riskpred.book.layout import REMOVE_TAG, TABLE_TAG, lay_out


def _notebooks(tmp_path):
    params = nbformat.v4.new_code_cell('epochs = 3  # training epochs\nscheme = "baseline"  # weight scheme')
    params.metadata["tags"] = ["parameters"]
    figure = nbformat.v4.new_code_cell("fig")
    figure.metadata["mystnb"] = {"figure": {"caption": "Predictions.", "name": "fig-predictions"}}
    kernel = {"kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"}}
    source = nbformat.v4.new_notebook(cells=[nbformat.v4.new_markdown_cell("# Title"), params, figure],
                                      metadata=kernel)
    nbformat.write(source, tmp_path / "source.ipynb")
    injected = nbformat.v4.new_code_cell("epochs = 12")
    injected.metadata["tags"] = ["injected-parameters"]
    executed = nbformat.v4.new_notebook(cells=[source.cells[0], params, injected, figure], metadata=dict(kernel))
    executed.metadata["papermill"] = {"parameters": {"epochs": 12}}
    nbformat.write(executed, tmp_path / "run.running.ipynb")
    return tmp_path / "run.running.ipynb", tmp_path / "source.ipynb"


def test_lay_out_hides_the_parameter_cells_and_shows_one_table(tmp_path):
    path, source = _notebooks(tmp_path)
    lay_out(path, source, "03_experiment_baseline")
    cells = nbformat.read(path, as_version=4).cells
    assert [REMOVE_TAG in c.metadata.get("tags", []) for c in cells] == [False, True, True, False, False]
    assert cells[2].id == "injected-parameters"  # not papermill's random one
    table = cells[3]
    assert table.cell_type == "markdown" and table.id == TABLE_TAG
    assert "<td><code>epochs</code></td><td><code>12</code></td><td><code>3</code></td><td>training epochs</td>" \
        in table.source  # the value used, the default it replaced, the comment
    assert "<td><code>scheme</code></td><td><code>&#x27;baseline&#x27;</code></td><td></td>" in table.source
    assert cells[4].metadata["mystnb"]["figure"] == {"caption": "Predictions.",
                                                     "name": "03_experiment_baseline-fig-predictions"}
    before = path.read_text()
    lay_out(path, source, "03_experiment_baseline")  # a second pass changes nothing
    assert path.read_text() == before


def test_a_title_template_names_each_run(tmp_path):
    path, source = _notebooks(tmp_path)
    for where in (source, path):
        notebook = nbformat.read(where, as_version=4)
        notebook.metadata["riskpred"] = {"title": "Experiment: {scheme}, {epochs} epochs"}
        nbformat.write(notebook, where)
    lay_out(path, source, "03_experiment_baseline")
    first = nbformat.read(path, as_version=4).cells[0]
    assert first.source == "# Experiment: baseline, 12 epochs"  # the used value, else the default
    before = path.read_text()
    lay_out(path, source, "03_experiment_baseline")
    assert path.read_text() == before
