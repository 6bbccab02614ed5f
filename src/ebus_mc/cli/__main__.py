"""``python -m ebus_mc.cli``: the same as the ``ebus-mc`` console script."""

# Lazy imports: start-up time: `ebus-mc --help` imports every command module (see _common)

from .app import app

app()
