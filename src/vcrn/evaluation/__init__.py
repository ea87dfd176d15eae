"""Evaluation against ground truth, which navigation never reads: errors, the experiment, the
demo, the report and its plots."""
