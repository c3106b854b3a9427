"""The `tether` command line (see `tether_cli.main`)."""
