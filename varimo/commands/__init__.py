"""One module per ``varimo`` subcommand; each defines ``register(subparsers)``."""
