"""How many processes pincal's pools start (pincal.cores): the number asked, else the
environment's cap, else one per core this process may use."""

import os

from pincal.cores import ENV, available, processes


def test_the_number_asked_comes_first_then_the_environment_then_the_cores(monkeypatch):
    monkeypatch.setenv(ENV, "3")
    assert processes(5) == 5 and processes() == 3 and processes(0) == 3
    monkeypatch.setenv(ENV, "0")
    assert processes() == 1  # never fewer than one
    for unset in ("", "  ", "many"):
        monkeypatch.setenv(ENV, unset)
        assert processes() == available()
    monkeypatch.delenv(ENV)
    assert processes() == available() == len(os.sched_getaffinity(0))
