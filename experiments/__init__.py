"""Experiments that reproduce the paper's tables and figures with flexjax."""
