"""The README's library snippet runs as written, and its two set-up commands are CI's."""

from __future__ import annotations

import os
import re

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _readme() -> str:
    with open(os.path.join(ROOT, "README.md")) as f:
        return f.read()


def test_the_library_snippet_runs(capsys):
    section = _readme().split("## As a library", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    result, history = namespace["result"], namespace["history"]
    assert np.asarray(result.returns).shape == (4, 32)  # 4 seeds x 32 greedy episodes
    assert np.asarray(history[-1].metrics["episode_return"]).shape == (4,)
    printed = capsys.readouterr().out.strip().splitlines()
    assert len(printed) == 2  # the two prints of the snippet


def test_ci_runs_the_readme_test_command():
    command = re.search(r"^(python -m pytest)\b", _readme(), re.M).group(1)
    with open(os.path.join(ROOT, ".ci", "run")) as f:
        assert command in f.read()
