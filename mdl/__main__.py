"""``python -m mdl``: the same as the ``mdl`` command."""

from .cli import entry

entry()
