"""Master algorithm, build, checks and the command line."""
