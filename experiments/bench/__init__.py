"""The performance suite of flexjax (a script, not a test): throughput, the NumPy loop,
gradients, the memory-bandwidth floor of the Grunwald-Letnikov history, and the targets.

Five tables, each row of tables 1 and 3 in a fresh process (a clean peak RSS):

1. Throughput (the ``batch`` table's rows): per surface, batch size, dtype and fractional
   method (``gl-full``: exact blocked GL over the whole history; ``gl-1000``: GL over the
   last 1,000 samples; ``soe``: full-memory GL as a window plus a sum of exponentials, O(1)
   per step), on one XLA CPU device or on one host device per core
   (``XLA_FLAGS=--xla_force_host_platform_device_count=<cores>``; the executable
   ``flexjax.simulate_batch`` calls with ``chunk_size = batch``, its batch axis sharded,
   from ``flexjax.compile_batch``). compile = its ahead-of-time ``.lower().compile()`` wall
   time (not in the run time); run = best of N calls of the compiled executable ended by
   ``block_until_ready``; sims/s, steps/s, peak RSS (``ru_maxrss``), x NumPy, and what the
   compiled step body holds (kernels per step: fusions, dots and copies XLA launches per
   sample; transcendental operations per scenario and sample).
2. The NumPy reference loop (``experiments/reference/``, float64), one scenario per surface and
   history, timed in the same run; table 1's x NumPy is that time x batch / run.
3. Gradients of a robust cost: J = mean over 64 scenarios (seed 0: k_e 10-1000 N/m and v_e
   0.1-10 N s/m log-uniform, payload m and viscous friction v +-25 %, Coulomb friction
   Gamma_c +-50 %) of RMSE + RMSV, with respect to the six default tunables S_p, S_d, mu,
   k_s, k_st and L (L_free = L_contact tied), through ``flexjax.simulate_vmap``: primal,
   ``jax.grad`` (reverse mode; flexjax checkpoints each 100-sample block) and
   ``jax.jacfwd`` (forward mode), each compiled ahead of time; time, peak RSS and time /
   primal of the same batch.
4. Floors: the machine's copy bandwidth (NumPy copy of a 256 MiB array, best of 5, bytes
   read + written / time); per GL row the bytes the exact blocked layout must read per step
   (per block: the weight slab, n_ops B (N_h - 1) words, read once per device and shared
   by its scenarios, plus each signal's history, b (N_h - 1) words; divided by B) and the
   time that takes for the run at that bandwidth; achieved fraction = floor / run. Beside
   it the measured time of the per-block slab products alone (one GEMM per block and
   signal, as XLA runs it here) and micro-benchmarks of the step body's parts: one scan
   step's fixed overhead, and the transcendental operations of a step at each batch size.
   soe moves O(1) words per step (a 16-sample window and ~40 tail states per signal).
5. Targets (measured value, met / not met).

The machine may be shared: the load average is printed before, after and per row.

Run::

    python -m experiments.bench [--quick | --full] [--json results/bench.json]
    python -m experiments.bench batch [--sizes 1 16 64]   # the throughput table alone
    python -m experiments.bench core                      # one simulation per configuration

Default (about 10 min on an idle 2-core machine; ~20 with the load at 5): PD^mu at batch 1,
64 and 256 in float64 with gl-full, gl-1000 and soe on one device, and at 256 on all cores;
float32 soe at 256; PI^lambda D^mu at 256 with gl-full and soe (also on all cores); PD (no
fractional operator) at 1 and 256 (and 256 on all cores) as the loop body's baseline; the
gradients of PD^mu with the three methods; the micro-benchmarks. ``--full``:
every surface, batch 1 / 64 / 256 / 1,024, both dtypes, all methods, 1 and all devices, the
gradients of both fractional surfaces (hours on 2 cores). ``--quick``: a smoke run of a
minute or two (PD^mu at 16 scenarios, gradients of 8 with gl-1000). Any of --surfaces,
--sizes, --dtypes, --methods or --devices replaces the product and drops the extra rows.
"""

from .command import add_arguments as add_arguments
from .command import run as run
