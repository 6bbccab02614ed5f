"""`ebus-mc cycles ...` (owned by the cycles work; see docs/INTERFACES.md)."""
import typer

app = typer.Typer(help="Drive cycles: list, show, stats, synthesize.", no_args_is_help=True)
