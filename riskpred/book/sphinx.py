"""Sphinx glue of the book (``_config.yml`` loads it as an extension).

Sphinx 7.4 writes an inline script twice when an extension adds it after the
HTML builder has started: once as added (its file name ``None``) and once
re-read from the registry before writing (its file name ``""``), which
compare unequal. sphinx-thebe adds its configuration that way, a
``const THEBE_JS_URL`` declaration, and every page then logs "Identifier
'THEBE_JS_URL' has already been declared" in the browser's console. Before a
page is rendered, this extension keeps the first of scripts that are the
same but for that ``None`` / ``""`` name, so each is declared once.
"""
from __future__ import annotations


def script_key(script) -> tuple:
    """What makes two of a page's scripts (Sphinx's ``_JavaScript``) the same:
    the file name (``None`` and ``""`` both meaning an inline script), the
    priority and the attributes, the inline body among them."""
    return (script.filename or "", script.priority, tuple(sorted(script.attributes.items())))


def drop_repeated_scripts(app, pagename, templatename, context, doctree) -> None:
    """``html-page-context`` handler: the page's scripts without repeats, in their order."""
    scripts = context.get("script_files")
    if not scripts:
        return
    seen, kept = set(), []
    for script in scripts:
        key = script_key(script)
        if key not in seen:
            seen.add(key)
            kept.append(script)
    context["script_files"] = kept


def setup(app) -> dict:
    app.connect("html-page-context", drop_repeated_scripts, priority=900)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
