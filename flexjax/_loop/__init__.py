"""The closed loop: the static configuration, one sample as named stages, the one ``lax.scan``
over the samples, the metrics (49), (50), batch summaries and memory estimates."""
