"""Newton's method per network (placeholder until the kernel lands)."""
from __future__ import annotations


class Newton:
    MAX_ITER = 100

    def __init__(self, options):
        self.options = options

    @staticmethod
    def applies(model, params, state) -> bool:
        return False
