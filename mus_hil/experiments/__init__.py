"""Experiments reproducing the paper's Table 1 and figures, and robustness cases."""
