"""Experiments: the paper's tables (rows, columns, paper numbers, budgets), the cached stage runner, reproduce, quickstart."""
