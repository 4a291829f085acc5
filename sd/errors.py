"""User-facing errors: the CLI prints them as one line, without a traceback."""


class UserError(Exception):
    """Bad input from the user (unknown task/method, malformed config, missing weights,
    corrupt checkpoint). The message names the bad value and, where there is a closed
    set, the valid choices."""


def unknown(kind: str, value, choices) -> UserError:
    """`unknown("task", "dmc/foo", TASKS)` -> UserError("unknown task 'dmc/foo'; valid: ...")."""
    choices = sorted(choices)
    return UserError(f"unknown {kind} {value!r}; valid: {', '.join(map(str, choices))}")


class RunStopped(Exception):
    """A training run stopped on request (SIGTERM, or a first Ctrl-C) at an episode end,
    after writing its checkpoint: not a failure of the run, but not a finished run either,
    so entry points print the message as one line and exit with 128 + the signal number
    (the shell's code for a process ended by that signal; Snakemake and SLURM see a job
    that did not finish, and the rerun resumes)."""

    def __init__(self, signum: int, step: int, saved: bool):
        import signal

        self.signum, self.step, self.saved = signum, step, saved
        name = signal.Signals(signum).name
        what = ("checkpoint written; rerun the same command to resume" if saved
                else "nothing to save yet; a rerun starts over")
        super().__init__(f"stopped by {name} at env step {step:,} ({what})")

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


def exit_code(prog: str, body) -> int:
    """Run an entry point's `body()` and turn the project's own ends into one stderr line and
    an exit status, so every command ends a user error, a requested stop and a second Ctrl-C
    the same way: UserError -> "PROG: error: ..." and 2; RunStopped -> "PROG: stopped by
    ..." and 128 + the signal; KeyboardInterrupt -> "PROG: interrupted" and 130. Anything
    else is a bug and keeps its traceback. `body` returns the status (None means 0)."""
    import sys

    try:
        return int(body() or 0)
    except UserError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except RunStopped as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
