"""Every option of every sub-command says what it does (issue 13 item 14)."""
from __future__ import annotations

import argparse

import pytest

from app.cli import build_parser


def _subparsers(parser):
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            return dict(a.choices)
    return {}


SUBS = _subparsers(build_parser())
for _name, _p in list(SUBS.items()):             # sub-sub-commands too (armcap study STEP)
    for _step, _sp in _subparsers(_p).items():
        SUBS[f"{_name} {_step}"] = _sp


def test_there_are_sub_commands():
    assert {"gui", "demo", "calibrate", "angles", "process", "export", "report"} <= set(SUBS)


@pytest.mark.parametrize("name", sorted(SUBS))
def test_every_option_has_a_help_text(name):
    missing = [a.option_strings[0] if a.option_strings else a.dest for a in SUBS[name]._actions
               if a.help != argparse.SUPPRESS and not isinstance(a, argparse._SubParsersAction)
               and not (a.help or "").strip()]
    assert not missing, f"armcap {name}: no help text for {', '.join(missing)}"


def test_gui_trial_default_is_the_trial_it_opens():
    from app.cli.cmd_gui import DEFAULT_DEMO_TRIAL
    gui = SUBS["gui"]
    trial = next(a for a in gui._actions if "--trial" in a.option_strings)
    assert DEFAULT_DEMO_TRIAL in trial.help and "the first task take" in trial.help
