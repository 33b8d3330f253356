"""The test suite changes no file of the checkout (issue 13).

tests/conftest.py records ``git status`` (and a hash of every file it lists) before the first test
and puts this test after every other one, nbval's notebook cells included.
"""

import subprocess

import pytest
from conftest import git_state

from petlab.paths import ROOT


def test_the_suite_left_the_checkout_as_it_found_it(git_state_at_start):
    if git_state_at_start is None:
        pytest.skip("not a git checkout (or no git): nothing to compare")
    now = git_state()
    if now == git_state_at_start:
        return
    appeared = sorted(set(now) - set(git_state_at_start))
    gone = sorted(set(git_state_at_start) - set(now))
    rewritten = sorted(k for k in set(now) & set(git_state_at_start) if now[k] != git_state_at_start[k])
    diff = subprocess.run(["git", "diff", "--stat"], cwd=ROOT, capture_output=True, text=True).stdout
    was = "clean" if not git_state_at_start else f"{len(git_state_at_start)} changed file(s)"
    pytest.fail(f"the test suite changed the checkout (it started {was}):\n"
                f"  new in git status: {appeared}\n  no longer in git status: {gone}\n"
                f"  changed again: {rewritten}\n{diff}")
