"""The `ebus-mc` command line: parses arguments and calls library functions."""

from __future__ import annotations

import typer

from .commands import cycles as _cycles_cmd
from .commands import report as _report_cmd
from .commands import sensitivity as _sens_cmd

app = typer.Typer(help="ebus-mc: electric city bus energy demand under uncertainty.", no_args_is_help=True,
                  pretty_exceptions_enable=False)
app.add_typer(_cycles_cmd.app, name="cycles")
app.command("sensitivity")(_sens_cmd.sensitivity)
app.command("report")(_report_cmd.report)


if __name__ == "__main__":
    app()
