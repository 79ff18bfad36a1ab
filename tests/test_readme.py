"""Every example in the README runs (examples are tests too): Python and shell blocks."""

import re
import shlex
from pathlib import Path

import pytest

from partcb.cli import build_parser, main

README = Path(__file__).resolve().parents[1] / "README.md"
TEXT = README.read_text()
BLOCKS = re.findall(r"```python\n(.*?)```", TEXT, flags=re.S)
SHELL = re.findall(r"```bash\n(.*?)```", TEXT, flags=re.S)
#: every ``partcb ...`` command of the shell blocks, in README order
COMMANDS = [
    shlex.split(part.strip())
    for block in SHELL
    for line in block.splitlines()
    for part in line.split("&&")
    if part.strip().startswith("partcb ")
]
#: the long runs: tests/test_paper.py and tests/test_compare.py run them (run_paper,
#: compare paper); here they are parsed as written
LONG = {("paper",), ("compare", "paper")}


def test_readme_has_examples():
    assert BLOCKS and COMMANDS


@pytest.mark.parametrize("code", BLOCKS, ids=[f"block{i}" for i in range(len(BLOCKS))])
def test_readme_example_runs(code, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    exec(compile(code, str(README), "exec"), {"__name__": "__readme__"})


def test_readme_shell_examples_run_as_written(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    ran = 0
    for argv in COMMANDS:
        args = argv[1:]
        if tuple(a for a in args[:2] if not a.startswith("-")) in LONG:
            build_parser().parse_args(args)  # the options exist as written
            continue
        rc = main(args)
        assert rc == 0, (argv, capsys.readouterr().err)
        ran += 1
    assert ran >= 3  # example, reduce, compare on the exported truss


def test_the_first_command_installs_what_the_examples_need():
    first = next(line for block in SHELL for line in block.splitlines() if "pip install" in line)
    extras = set(re.search(r'pip install "\.\[([^\]]*)\]"', first).group(1).split(","))

    def metis(a):  # reduce --subdomains N > 1, or compare on a model file (default 2)
        if "--subdomains" in a:
            return a[a.index("--subdomains") + 1] != "1"
        return a[1] == "compare" and "paper" not in a and "--partition" not in a

    uses_metis = any(metis(a) for a in COMMANDS)
    uses_control = any(a[1] == "compare" for a in COMMANDS)  # balanced truncation
    assert (not uses_metis or "metis" in extras) and (not uses_control or "control" in extras)
