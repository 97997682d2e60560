"""Robustness campaigns: Monte-Carlo closed loops of a scenario case, chunked as Dask tasks.

``sampling`` draws what varies, ``batch`` runs a batch of closed loops on the generated numpy
code, ``campaign`` chunks, stores, distributes and summarises (``modelgen sweep``).
"""
