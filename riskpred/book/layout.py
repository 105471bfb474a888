"""How an executed notebook reads in the book: the parameters as a table, unique figure names.

``riskpred book`` applies ``lay_out`` to every notebook papermill has executed,
before it moves it into place. The notebook's code and outputs stay as they
ran; only cell metadata and one inserted markdown cell change:

* the ``parameters`` cell and papermill's ``injected-parameters`` cell (given
  a fixed cell id) get the ``remove-cell`` tag (Jupyter Book leaves them out), and a markdown table
  after them shows each parameter once: the value this run used, its default
  where the profile changed it, and its meaning (the comment in the
  parameters cell);
* a figure named in a cell's ``mystnb.figure.name`` gets the executed
  notebook's name in front, so the runs of one notebook under several
  parameter sets (chapter 03) do not share a Sphinx label; the caption stays;
* a notebook whose metadata holds a title template (``riskpred.title``, e.g.
  ``"Experiment: {scheme}, seed {seed}"``, filled from the parameters) gets it
  as its first heading, so that each run of it has a page title of its own.
"""
from __future__ import annotations

import ast
import html
from pathlib import Path
from typing import Any

PARAMETERS_TAG = "parameters"
INJECTED_TAG = "injected-parameters"
TABLE_TAG = "parameters-table"  # marks the inserted cell, so laying out twice changes nothing
REMOVE_TAG = "remove-cell"


def _tags(cell) -> list[str]:
    return cell.get("metadata", {}).get("tags", [])


def _shown(value: Any) -> str:
    return html.escape(repr(value))


def _default(source: str) -> Any:
    """The default of a parameter as papermill's inspection gives it (source text), as a value."""
    try:
        return ast.literal_eval(source)
    except (ValueError, SyntaxError):
        return source


def parameters_table(declared: dict[str, dict], used: dict[str, Any]) -> str:
    """Markdown (an HTML table) of every declared parameter (papermill's
    ``inspect_notebook``: name -> default source and help) with the value
    ``used`` gave it, else its default."""
    rows = []
    for name, info in declared.items():
        default = _default(info.get("default", ""))
        value = used.get(name, default)
        changed = name in used and value != default
        rows.append(f"<tr><td><code>{html.escape(name)}</code></td><td><code>{_shown(value)}</code></td>"
                    f"<td>{'<code>' + _shown(default) + '</code>' if changed else ''}</td>"
                    f"<td>{html.escape(info.get('help') or '')}</td></tr>")
    head = "<tr><th>parameter</th><th>value used</th><th>default (where changed)</th><th>meaning</th></tr>"
    # folded: a reader opens it on demand, and the chapter's own start stays on the first screen
    return ("<details>\n<summary><b>Parameters of this run</b></summary>\n\n<table class=\"riskpred-parameters\">\n"
            "<thead>" + head + "</thead>\n<tbody>\n" + "\n".join(rows) + "\n</tbody>\n</table>\n</details>\n")


def lay_out(path: Path, source: Path, name: str) -> None:
    """Apply the book layout (module docstring) to the executed notebook ``path``
    of the source notebook ``source``, in place; ``name`` is the executed
    notebook's name in the book (its file stem)."""
    import nbformat
    import papermill

    notebook = nbformat.read(path, as_version=4)
    declared = papermill.inspect_notebook(str(source))
    used = notebook.metadata.get("papermill", {}).get("parameters", {})
    cells = [c for c in notebook.cells if TABLE_TAG not in _tags(c)]
    last = None
    for i, cell in enumerate(cells):
        tags = _tags(cell)
        if PARAMETERS_TAG in tags or INJECTED_TAG in tags:
            if REMOVE_TAG not in tags:
                tags.append(REMOVE_TAG)  # the cell's own list: these cells always carry tags
            if INJECTED_TAG in tags:
                cell.id = INJECTED_TAG  # papermill draws a new id each run; a fixed one keeps references stable
            last = i
        figure = cell.get("metadata", {}).get("mystnb", {}).get("figure")
        if figure and figure.get("name") and not figure["name"].startswith(f"{name}-"):
            figure["name"] = f"{name}-{figure['name']}"
    template = notebook.metadata.get("riskpred", {}).get("title")
    if template:
        values = {key: _default(info.get("default", "")) for key, info in declared.items()} | dict(used)
        _retitle(cells, template.format(**values))
    if last is not None and declared:
        table = nbformat.v4.new_markdown_cell(parameters_table(declared, used))
        table.id = TABLE_TAG  # a fixed cell id: the committed references do not change run to run
        table.metadata["tags"] = [TABLE_TAG]
        cells.insert(last + 1, table)
    notebook.cells = cells
    nbformat.write(notebook, path)


def _retitle(cells, title: str) -> None:
    """Make ``title`` the first level-1 heading of the first markdown cell that has one."""
    for cell in cells:
        lines = cell.source.splitlines()
        if cell.cell_type == "markdown" and lines and lines[0].startswith("# "):
            cell.source = "\n".join([f"# {title}", *lines[1:]])
            return
