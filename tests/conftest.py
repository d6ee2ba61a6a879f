"""Fixtures shared by the test modules (pytest reads this file itself).

``model_and_batch``: the AEN algorithms' one-fixed-batch copy of the module's ``filled_model`` (tests/aen_family.py).
"""

from tests.aen_family import model_and_batch

__all__ = ["model_and_batch"]
