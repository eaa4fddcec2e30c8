"""Every ``wair-*`` console command: one module per command, and the flag convention
(:mod:`wair_gym.cli.flags`) that derives each command line from its config dataclass."""
