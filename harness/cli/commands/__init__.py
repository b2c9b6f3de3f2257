"""CLI subcommands, one module each, each exposing ``add_subparser(subparsers)``."""
