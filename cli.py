"""The ``ap`` command: a thin click front end over the packages.

Sub-commands live beside the code they drive (``bench/commands.py``, ``vessel/commands.py``, ...)
and are imported only when invoked, so ``ap --help`` stays fast and a broken optional stack (say,
training dependencies) does not take down the drive loop.
"""

from __future__ import annotations

import importlib
import os
import sys
from dataclasses import dataclass

import click

# name -> "module:attribute" of a click command or group.
SUBCOMMANDS: dict[str, str] = {
    "bench": "bench.commands:bench",
    "hull": "vessel.commands:hull",
    "review": "certify.commands:review",
    "drive": "autopilot.drive.commands:drive",
    "sim-boat": "autopilot.drive.commands:sim_boat",
    "certify": "certify.commands:certify",
    "train": "rl.commands:train",
    "sweep": "sweep.commands:sweep",
    "trials": "vessel.trials.commands:trials",
}

# Commands with --allocator. The shipped policy lives in rl/, and autopilot/ must not import rl/:
# the composition root registers the learned allocator with it before such a command is built.
ALLOCATOR_COMMANDS: frozenset[str] = frozenset({"certify", "drive"})
TRAINED_ALLOCATOR_MODULE = "rl.runtime"


@dataclass
class CliContext:
    """Global options every sub-command can read from ``ctx.obj``."""

    arch: str
    """Requested Taichi backend: auto, cpu, cuda or vulkan."""
    threads: int | None
    """CPU threads for Taichi (None: every core)."""
    worker_setup: tuple[str, ...] = (f"{TRAINED_ALLOCATOR_MODULE}:register",)
    """``module:function`` hooks a worker process (``ap certify --ray``) calls before it builds an
    allocator: the registrations this root makes in its own process."""

    def init_runtime(self):
        """Initialise Taichi on the requested arch; a missing device is a click error."""
        from taichi_ocean import runtime

        try:
            return runtime.init(self.arch, self.threads)
        except runtime.ArchUnavailableError as exc:
            raise click.ClickException(str(exc)) from None


class LazyGroup(click.Group):
    """A click group whose sub-commands are imported on first use."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(SUBCOMMANDS)

    def get_command(self, ctx: click.Context, cmd_name: str):
        target = SUBCOMMANDS.get(cmd_name)
        if target is None:
            return None
        if cmd_name in ALLOCATOR_COMMANDS:
            importlib.import_module(TRAINED_ALLOCATOR_MODULE).register()  # "nn", policy paths
        module_name, attr = target.split(":")
        return getattr(importlib.import_module(module_name), attr)


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("ap")
    except PackageNotFoundError:
        return "unknown"


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(version=_version(), prog_name="ap")
@click.option(
    "--arch",
    type=click.Choice(["auto", "cpu", "cuda", "vulkan"], case_sensitive=False),
    default=lambda: os.environ.get("AP_ARCH", "auto"),
    show_default="auto, or $AP_ARCH",
    help="Taichi backend: auto tries CUDA, then Vulkan, then CPU.",
)
@click.option(
    "--threads",
    type=click.IntRange(min=1),
    default=None,
    help="CPU threads for Taichi [default: every core].",
)
@click.pass_context
def main(ctx: click.Context, arch: str, threads: int | None) -> None:
    """ap: train, certify and drive a path-following autopilot for a 15 m twin-drive boat."""
    ctx.obj = CliContext(arch=arch.lower(), threads=threads)


if __name__ == "__main__":
    sys.exit(main())
