"""The command line: ``steer-sil`` and its subcommands."""
