"""One module per ``rrlfd`` subcommand: each has a frozen dataclass ``Args`` and ``run(args) -> dict``."""
