"""Sub-commands of ``slamuzero``; one module per command, each with ``add_parser(subparsers)``."""
