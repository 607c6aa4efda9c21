"""Evaluation of trained checkpoints and the report (``python evaluate.py``,
``python -m gmnn evaluate``). See docs/evaluation.md."""

from gmnn.evaluation.evaluate import evaluate, evaluate_checkpoints, evaluate_model

__all__ = ["evaluate", "evaluate_checkpoints", "evaluate_model"]
