"""Sweeps: grids of ``placebench run`` cells executed as Ray tasks (``placebench sweep``).

Modules: :mod:`~placebench.sweep.spec` (the TOML spec and its checks), :mod:`~placebench.sweep.cells` (one
cell: id, run, resume test), :mod:`~placebench.sweep.state` (``sweep.json``), :mod:`~placebench.sweep.engine`
(Ray), :mod:`~placebench.sweep.runner` (the whole sweep), :mod:`~placebench.sharded_extraction` (sharded
descriptor extraction) and :mod:`~placebench.sweep.testing` (fault-injecting localizers for tests).
Nothing here imports Ray until a sweep starts, nor torch. Worker thread counts:
:func:`placebench.thread_pools.configure_threads`.
"""
