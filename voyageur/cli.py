"""The `voyageur` command: its groups, loaded when they are called.

Each group lives in `voyageur.commands.<name>` and is imported only when a command line names
it, so `voyageur --help` and `voyageur plan solve` never pay for SQLAlchemy, Torch or OSQP.
The table below is the root's help; a test checks that it matches each group's own.

A user error (`VoyageurError`) prints one line naming the problem and exits with 2.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from importlib import import_module
from typing import Annotated, Any

import typer
from typer.core import TyperGroup

from shared.errors import VoyageurError

__all__ = ["GROUPS", "Group", "app", "every_command", "main"]


@dataclass(frozen=True)
class Group:
    """One command group: its module (which defines `app`), its one-line help, and the extra
    its commands need beyond the core install (`pip install 'voyageur[server]'`)."""

    module: str
    help: str
    extra: str | None = None

    def load(self) -> typer.Typer:
        app: typer.Typer = import_module(self.module).app
        return app

    def missing(self, name: str, exc: ModuleNotFoundError) -> VoyageurError:
        """What to say when a command of the group needs a library this install lacks."""
        extra = self.extra or "dev"
        return VoyageurError(
            f"`voyageur {name}` needs {exc.name}, which is not installed: "
            f"pip install 'voyageur[{extra}]'"
        )


GROUPS: dict[str, Group] = {
    "demo": Group(
        "voyageur.commands.demo",
        "The whole product on a synthetic lake: scenes to a policy, and with --serve a boat "
        "sailing it live.",
        "dev",
    ),
    "plan": Group(
        "voyageur.commands.plan",
        "Solve PCCTP instances exactly, check policies, compare with the baselines.",
    ),
    "lake": Group(
        "voyageur.commands.lake",
        "From satellite scenes to a lake graph: synthetic areas, fetch, water mask, graph.",
        "server",
    ),
    "server": Group(
        "voyageur.commands.server",
        "The mission server: serve the API and web map, API tokens.",
        "server",
    ),
    "onboard": Group(
        "voyageur.commands.onboard",
        "The boat's processes over Eclipse Zenoh: Atom, Jetson, field laptop, simulated boat.",
        "boat",
    ),
    "sim": Group(
        "voyageur.commands.sim",
        "The simulator: sail policies in sampled worlds, scenario suites, camera frames.",
        "boat",
    ),
    "perception": Group(
        "voyageur.commands.perception",
        "Camera water segmentation: auto-labels, training, evaluation, the waterline.",
        "train",
    ),
    "bench": Group(
        "voyageur.commands.bench",
        "Benchmarks: planner, lake pipeline, API, simulator, local stack, perception.",
        "dev",
    ),
}


_OURS = {"voyageur", "shared", "server", "onboard"}  # a missing one of these is a bug


class _Listed(typer.core.TyperCommand):
    """A group as the root's help lists it, before anything of it is imported."""


class LazyGroups(TyperGroup):
    """The root: lists `GROUPS` from the table, imports a group when it is invoked."""

    def list_commands(self, ctx: Any) -> list[str]:
        return list(GROUPS)

    def get_command(self, ctx: Any, cmd_name: str) -> Any:
        if cmd_name in self.commands:
            return self.commands[cmd_name]
        group = GROUPS.get(cmd_name)
        if group is None:
            return None
        return _Listed(name=cmd_name, help=group.help, callback=None)

    def load(self, name: str) -> Any:
        """The group `name`, imported now (a library an extra brings that is missing is
        named by `main`)."""
        if name not in self.commands:
            command = typer.main.get_command(GROUPS[name].load())
            command.name = name
            self.commands[name] = command
        return self.commands[name]

    def resolve_command(self, ctx: Any, args: list[str]) -> Any:
        if args and args[0] in GROUPS:
            self.load(args[0])
        return super().resolve_command(ctx, args)


app = typer.Typer(
    cls=LazyGroups,
    help="Mission planning for lake-sampling robot boats: satellite images to stochastic lake "
    "graphs, exact PCCTP-AO* policies, and their execution on the boat.",
    name="voyageur",
    no_args_is_help=True,
    rich_markup_mode="markdown",
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def _root(
    log_level: Annotated[
        str,
        typer.Option(
            help="Log this and above to stderr: debug, info, warning or error "
            "(the boat's processes write JSON lines).",
            envvar="VOYAGEUR_LOG_LEVEL",
        ),
    ] = "info",
) -> None:
    """Mission planning for lake-sampling robot boats."""
    from shared.logs import configure

    try:
        configure(log_level)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--log-level") from None


def every_command() -> LazyGroups:
    """The whole command tree with every group imported (for docs and tests)."""
    root = typer.main.get_command(app)
    assert isinstance(root, LazyGroups)
    for name in GROUPS:
        root.load(name)
    return root


def main(argv: list[str] | None = None) -> None:
    """Entry point: user errors become one clear line on stderr and exit status 2."""
    args = sys.argv[1:] if argv is None else argv
    try:
        try:
            app(args=args, prog_name="voyageur")
        except ModuleNotFoundError as exc:  # a command needing an extra this install lacks
            group = next((a for a in args if a in GROUPS), None)
            if group is None or exc.name is None or exc.name.split(".")[0] in _OURS:
                raise
            raise GROUPS[group].missing(group, exc) from None
    except VoyageurError as exc:
        from rich.markup import escape

        from voyageur.console import err

        err.print(f"[red]error:[/] {escape(str(exc))}", highlight=False, soft_wrap=True)
        sys.exit(2)
