"""The root of coquad's exceptions.

Every module has one exception type of its own (as in evo), all derived from `CoquadError`, so
the CLI can turn any of them into one clear line and exit code 2, while library users can catch
exactly the kind they care about.
"""


class CoquadError(Exception):
    """Base class of every error coquad raises on bad input."""
