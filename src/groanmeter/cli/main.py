"""The ``groanmeter`` command group: one module per subcommand, loaded lazily.

A subcommand ``NAME`` lives in ``groanmeter/cli/NAME.py`` as ``command``.
Runtime problems (:class:`~groanmeter.errors.GroanmeterError`) are printed as
one line on stderr with exit status 1; bad option values exit 2 (click).
SIGTERM ends a command like Ctrl-C does, through every ``finally`` (so
temporary ``.part`` files are removed and no output is half-written), with
one line on stderr and exit status 143 (128 + SIGTERM).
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
import sys  # noqa: E402
import threading  # noqa: E402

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


#: Exit status of a command ended by SIGTERM (the shell's 128 + signal number).
EXIT_TERMINATED = 128 + signal.SIGTERM


def _terminate_cleanly(owner_pid: int):
    """A SIGTERM handler that unwinds the command (SystemExit) in process ``owner_pid``.

    Worker processes forked from the command inherit the handler; there it
    restores the default action and re-raises the signal, so they just die
    (their parent cleans up).
    """

    def handler(signum, frame):
        if os.getpid() != owner_pid:
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
            return
        signal.signal(signum, signal.SIG_IGN)  # a second SIGTERM must not interrupt cleanup
        print("Error: terminated by SIGTERM; no partial output left", file=sys.stderr)
        raise SystemExit(EXIT_TERMINATED)

    return handler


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
    reader = sys.modules.get("groanmeter.io.soundfile_reader")
    if reader is not None:  # a new command (CliRunner, notebooks) gives its own notes
        reader.NOTED.clear()
    in_main_thread = threading.current_thread() is threading.main_thread()
    if in_main_thread and signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _terminate_cleanly(os.getpid()))
    ctx = click.get_current_context()
    ctx.obj = {"quiet": quiet}
