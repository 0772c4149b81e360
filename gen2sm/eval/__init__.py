"""Evaluation: metrics and runners (synthetic pairs with the oracle backbone for now)."""
