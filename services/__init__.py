"""ZeroMQ processes over the libraries, and their clients.

The finger mouse: ``schemas`` (every message, one ``SchemaError``), ``bus``
(framing, endpoints, CURVE), ``source`` (frame source process),
``tracker_worker`` (tracker worker process), ``serve`` (both as child
processes), ``client`` (the typed subscriber), and the commands ``demo``,
``subscribe`` and ``pointer`` (run as ``fingermouse demo|subscribe|pointer``).
The walker: ``walker_service`` (``walker service``: capture jobs on Dask,
journaled by ``walker_jobs``, each run by ``walker_task``) and
``walker_client`` (``walker submit`` and ``walker jobs``). Benchmarks:
``latency_bench``, ``memory_bench``, ``walker_bench``.

Only this package uses sockets. It imports ``fingermouse``, ``walker`` and
``svmap``; they never import it, except their command lines, which name its
modules lazily (``tests/test_layers.py``, ``docs/architecture.md``).
"""
