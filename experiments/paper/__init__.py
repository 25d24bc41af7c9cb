"""The paper's results: Table III and Figures 7-12 (one module per command), the figure
runner they share."""
