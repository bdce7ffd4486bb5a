"""Old name of the bus client: :mod:`services.client` (re-exported).

The client lives in ``services`` beside the wire schemas it reads; this
module only keeps ``from fingermouse.client import Subscriber`` working. It
is the one ``fingermouse`` module allowed to import ``services``
(``tests/test_layers.py`` names it); new code imports ``services.client``.
"""

from services.client import DEFAULT_TOPICS, Subscriber

__all__ = ["DEFAULT_TOPICS", "Subscriber"]
