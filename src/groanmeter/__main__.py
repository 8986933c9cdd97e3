"""``python -m groanmeter``: the ``groanmeter`` command."""

from groanmeter.cli.main import cli

cli(prog_name="groanmeter")
