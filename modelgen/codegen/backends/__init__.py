"""Code-generation backends, one package per language: ``c`` (C99) and ``numpy``.

Each holds its expression printer and its generation (the templates stay in the top-level
``templates/c`` and ``templates/numpy``); the C backend also its :class:`~.c.CConfig`.
"""
