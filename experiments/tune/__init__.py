"""The tuning applications: ``flexjax tune`` (its setup, reports, every surface), the tuning
study and its report, the landscape between optima, the cost model, and the measured
chattering trade-off and multi-start studies."""
