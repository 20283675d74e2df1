"""Command-line interface (``artimodel``); see :mod:`artimodel.cli.main`."""
