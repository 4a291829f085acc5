"""User-facing errors: the CLI prints them as one line, without a traceback."""


class UserError(Exception):
    """Bad input from the user (unknown task/method, malformed config, missing weights,
    corrupt checkpoint). The message names the bad value and, where there is a closed
    set, the valid choices."""


def unknown(kind: str, value, choices) -> UserError:
    """`unknown("task", "dmc/foo", TASKS)` -> UserError("unknown task 'dmc/foo'; valid: ...")."""
    choices = sorted(choices)
    return UserError(f"unknown {kind} {value!r}; valid: {', '.join(map(str, choices))}")
