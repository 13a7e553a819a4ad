"""The `sketch2motion` command.

Sub-commands are discovered through the ``sketch2motion.commands`` entry-point group (declared in
pyproject.toml), so the pipeline package never imports the worker or the API: those packages
register their own commands (`worker`, `keys`, `gc`, `serve`).
"""

from __future__ import annotations

import os
import sys
from importlib.metadata import entry_points

import click

# OpenMP threads that spin while idle make torch many times slower when the CPU is shared (a
# worker beside the API, several workers on one machine). The commands are this process's
# composition root, so they choose the passive policy before any command imports torch.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


class _EntryPointGroup(click.Group):
    """A click group whose commands are loaded lazily from entry points."""

    def _eps(self) -> dict:
        return {ep.name: ep for ep in entry_points(group="sketch2motion.commands")}

    def list_commands(self, ctx):
        return sorted(set(super().list_commands(ctx)) | set(self._eps()))

    def get_command(self, ctx, name):
        cmd = super().get_command(ctx, name)
        if cmd is not None:
            return cmd
        ep = self._eps().get(name)
        if ep is None:
            return None
        try:
            return ep.load()
        except (ImportError, AttributeError) as exc:  # a part not installed in this deployment
            return click.Command(name, help=f"(unavailable: {exc})",
                                 callback=lambda error=exc: _unavailable(name, error))


def _unavailable(name: str, exc: Exception) -> None:
    click.echo(f"sketch2motion {name}: unavailable here ({exc})", err=True)
    sys.exit(2)


@click.group(cls=_EntryPointGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="sketch2motion")
def main() -> None:
    """Turn a drawing (or a mesh) and a sentence into an animated glTF and a preview MP4."""
