"""Many scenarios at once: ``vmap`` batches in chunks, scenario grids and samples, host devices,
several processes (``jax.distributed``) and the compiler options of the loop's executables."""
