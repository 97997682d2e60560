"""``modelgen tune``: CMA-ES over a case's fields, judged on compiled closed loops."""
