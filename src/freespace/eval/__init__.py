"""Evaluation: metrics, tables and figures (``freespace.eval.figures`` draws CGMs and depth images)."""
