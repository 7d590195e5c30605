"""`python -m iso_mj ...` is the `iso-mj` command."""

from iso_mj.cli import app

app(prog_name="iso-mj")
