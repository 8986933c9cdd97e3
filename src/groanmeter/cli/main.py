"""The ``groanmeter`` command group: one module per subcommand, loaded lazily.

A subcommand ``NAME`` lives in ``groanmeter/cli/NAME.py`` as ``command``.
Runtime problems (:class:`~groanmeter.errors.GroanmeterError`) are printed as
one line on stderr with exit status 1; bad option values exit 2 (click).
"""

from __future__ import annotations

import os

# The model's matrices are tiny (4-8 DOF): a multi-threaded BLAS makes each
# simulation several times slower, and worker processes oversubscribe the
# cores. Set before numpy is first imported; a user's explicit setting wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import importlib  # noqa: E402
import importlib.util  # noqa: E402
import logging  # noqa: E402
import signal  # noqa: E402

import click  # noqa: E402

from groanmeter import __version__  # noqa: E402
from groanmeter.errors import GroanmeterError  # noqa: E402

#: Subcommand name -> one-line help, in the order ``--help`` lists them.
COMMANDS = {
    "detect": "Find groan and creak events (significant spikes) per channel.",
    "metrics": "Q1-Q4 severity metrics, levels and Table 1 per event.",
    "spectrum": "Narrowband and band-limited spectra, stick-slip orders.",
    "waterfall": "Short-time spectra over an event (waterfall, spectrogram).",
    "plot": "Time histories with detected events shaded.",
    "simulate": "Simulate the 4-DOF stick-slip model to an HDF5 recording.",
    "modes": "Damped frequencies, damping ratios and mode shapes.",
    "sweep": "Motion-type and stick-slip frequency map over parameters.",
    "compare": "Model vs measurement report: where the model fails.",
    "fit": "Calibrate model (and effect) parameters to a measurement.",
    "diagnose": "Name the physical effect the model is missing.",
    "synth": "Measured-like recordings with a hidden physical effect.",
    "batch": "Run the analysis over a test campaign into one HDF5 store.",
    "report": "Campaign statistics report from a batch store.",
}


def _available(name: str) -> bool:
    return importlib.util.find_spec(f"groanmeter.cli.{name}") is not None


class LazyGroup(click.Group):
    """A group that imports a subcommand's module only when it is used."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return [name for name in COMMANDS if _available(name)]

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in COMMANDS or not _available(cmd_name):
            return None
        return importlib.import_module(f"groanmeter.cli.{cmd_name}").command

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        rows = [(name, COMMANDS[name]) for name in self.list_commands(ctx)]
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except GroanmeterError as exc:
            raise click.ClickException(str(exc)) from None


def _exit_on_sigterm(signum: int, _frame) -> None:
    """SIGTERM unwinds like Ctrl-C: temporary outputs are removed, worker processes stopped."""
    raise SystemExit(128 + signum)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="groanmeter")
@click.option("-v", "--verbose", count=True, help="More log output on stderr (-v info, -vv debug).")
@click.option("-q", "--quiet", is_flag=True, help="No progress or log output on stderr.")
def cli(verbose: int, quiet: bool) -> None:
    """Brake creep-groan analysis and stick-slip simulation.

    Results go to stdout (tables, or JSON with --json); logs and progress go
    to stderr. Every command has --help.
    """
    level = (
        logging.ERROR if quiet else (logging.WARNING, logging.INFO, logging.DEBUG)[min(verbose, 2)]
    )
    logging.basicConfig(level=level, format="groanmeter: %(message)s")
    signal.signal(signal.SIGTERM, _exit_on_sigterm)
    ctx = click.get_current_context()
    ctx.obj = {"quiet": quiet}
