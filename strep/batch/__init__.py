"""Many compiles at once: ``strep batch`` on a local process pool (default) or on Ray.

The pieces, in the order a batch uses them:

- ``manifest``: the YAML manifest model (:class:`BatchManifest`) and its loader;
- ``plan``: manifest -> :class:`PairJob` list, each keyed by a content hash;
- ``executors``: :func:`run_jobs` over sequential / process-pool / Ray executors, the
  generic API ``strep bench`` reuses for its trials;
- ``jobs``: :class:`JobResult` and the in-worker wrapper;
- ``outputs``: atomic job output directories and their completion markers;
- ``compile_job``: :func:`run_compile_job`, the one call into the compiler;
- ``summary``: the CSV / markdown table; ``runner``: :func:`run_batch` tying it together;
- ``probe``: small real job functions that test executors without the compiler.

Importing this package is light (no numpy, no ray); import the submodules you need.
"""
