"""The Jupyter Book of the study: the runner that executes the notebooks with a
profile's parameters (``runner``), how an executed notebook reads in the book
(``layout``), a Sphinx fix that writes each inline script once (``sphinx``),
and the browser check of the built pages (``check``)."""
