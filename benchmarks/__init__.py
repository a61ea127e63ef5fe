"""Benchmarks of sb3-po2pe: throughput (``throughput.py``), PO²PE curves (``thesis_curves.py``) and the comparison
studies of the thesis (``python -m benchmarks.compare``, see ``docs/compare.md``)."""
