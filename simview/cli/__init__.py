"""Command-line interface: one thin module per stage (see :mod:`simview.cli.main`)."""
