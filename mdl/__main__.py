"""``python -m mdl``: the same as the ``mdl`` command."""

from .ui.cli import entry

entry()
