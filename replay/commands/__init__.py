"""One module per ``replay`` subcommand: ``configure(parser)`` and ``main(namespace) -> int``."""
