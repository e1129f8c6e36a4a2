"""Moved to `ti_tendon.studies.bench` (every study is ``studies/<name>.py``).
Kept only because tests/test_newton.py imports ``_lattice_problem`` from here;
delete it when that test imports from `ti_tendon.studies.bench`."""
from .studies.bench import _lattice_problem, main  # noqa: F401
