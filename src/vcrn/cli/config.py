"""``vcrn config dump``: every configuration key with its value and meaning."""

from __future__ import annotations

import typer

from vcrn import config as config_file
from vcrn.cli.common import ConfigFile, Settings, chosen_config


def dump_command(config: ConfigFile = None, settings: Settings = None) -> None:
    """Print every key with its default (or the value that --config and --set give) and meaning,
    as a YAML file that --config reads back."""
    typer.echo(config_file.dump_config(chosen_config(config, settings)), nl=False)


def register(app: typer.Typer) -> None:
    """Add ``vcrn config`` to the CLI."""
    group = typer.Typer(no_args_is_help=True, help="The configuration: every key, its value and meaning.")
    group.command("dump")(dump_command)
    app.add_typer(group, name="config")
