"""``python -m ebus_mc.cli``: the same as the ``ebus-mc`` console script."""

from .app import app

app()
