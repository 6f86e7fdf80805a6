"""Post-flight energy report: the paper's Table 5 figures, plots and a two-flight comparison."""
