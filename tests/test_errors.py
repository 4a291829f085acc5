"""sd.errors.exit_code: the one way every entry point (sd, baselines/*/train.py) ends a user
error, a requested stop and a second Ctrl-C."""
from __future__ import annotations

import signal

import pytest

from sd.errors import RunStopped, UserError, exit_code, unknown


def _raise(exc):
    def body():
        raise exc
    return body


def test_user_error_is_one_line_and_status_2(capsys):
    assert exit_code("tia", _raise(unknown("task", "mw/nope", ["mw/a", "mw/b"]))) == 2
    assert capsys.readouterr().err == "tia: error: unknown task 'mw/nope'; valid: mw/a, mw/b\n"


def test_requested_stop_exits_with_the_signal_status(capsys):
    status = exit_code("sd", _raise(RunStopped(signal.SIGTERM, 12_000, saved=True)))
    assert status == 128 + signal.SIGTERM
    assert capsys.readouterr().err == ("sd: stopped by SIGTERM at env step 12,000 "
                                       "(checkpoint written; rerun the same command to resume)\n")


def test_second_ctrl_c_is_130_without_traceback(capsys):
    assert exit_code("tdmpc2", _raise(KeyboardInterrupt())) == 130
    assert capsys.readouterr().err == "tdmpc2: interrupted\n"


def test_body_status_passes_through_and_bugs_keep_their_traceback():
    assert exit_code("sd", lambda: None) == 0
    assert exit_code("sd", lambda: 3) == 3
    with pytest.raises(ZeroDivisionError):
        exit_code("sd", lambda: 1 / 0)
    with pytest.raises(ValueError):             # not a UserError: a bug, shown in full
        exit_code("sd", _raise(ValueError("x")))
