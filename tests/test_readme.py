"""README.md stays true: its Python example runs as written and does what its comments say."""

import re
from pathlib import Path

import numpy as np

from solver.motion_file import load_motion

README = Path(__file__).resolve().parent.parent / "README.md"


def _python_blocks() -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", README.read_text(encoding="utf-8"), re.S | re.M)


def test_the_python_example_runs_and_says_what_it_does(tmp_path, monkeypatch):
    """The block under *The solver from Python* (the only Python block) runs in a fresh
    namespace; its feet-planted motion is saved, Fig. 7's push steps three times with a ratio
    per contact, and subject 2's preset gives its ratio and stiffness on top of the base."""
    blocks = _python_blocks()
    assert len(blocks) == 1, "a new Python block in README.md needs a check here"
    monkeypatch.chdir(tmp_path)  # the example saves motion.npz in the working directory
    ns: dict = {}
    exec(compile(blocks[0], str(README), "exec"), ns)
    saved = load_motion(tmp_path / "motion.npz")
    assert len(saved.time) == round(3.0 / saved.dt) + 1
    result = ns["result"]
    assert result.outcome == "stepped" and result.summary["steps"] == 3  # "3 steps"
    contacts = result.summary["contacts"]
    assert len(contacts) == 3 and all(np.isfinite(c["ratio"]) for c in contacts)
    step = ns["step"]
    assert (step.timing, step.alpha_ratio, step.leg_stiffness) == ("immediate", 1.07, 17.9e3)


def test_the_status_line_quotes_fig7_and_fig9():
    """The status paragraph's figures are the solver's: Fig. 7's three step lengths and Fig. 9's
    step and ratio, to the digits it prints."""
    from solver.character import default_character
    from solver.push import Push
    from solver.simulate import SimulationConfig
    from solver.stepping import StepConfig, simulate_stepping

    text = README.read_text(encoding="utf-8")
    fig9 = re.search(r"takes one step of ([0-9.]+) m with α_c/θ_c = ([0-9.]+)", text)
    fig7 = re.search(r"takes three steps \(([0-9., ]+) m\)", text)
    assert fig9 and fig7
    character = default_character()
    runs = {}
    for name, duration, timing in (("fig7", 0.4, "auto"), ("fig9", 0.1, "immediate")):
        push = Push.from_heading(300.0, "forward", start_s=0.2, duration_s=duration)
        runs[name] = simulate_stepping(character, push, SimulationConfig(total_s=3.0),
                                       StepConfig(timing=timing)).summary  # fmt: skip
    lengths = [float(x) for x in fig7.group(1).split(",")]
    assert [round(x, 2) for x in runs["fig7"]["step_lengths_m"]] == lengths
    (c9,) = runs["fig9"]["contacts"]
    assert round(c9["step_length_m"], 2) == float(fig9.group(1))
    assert round(c9["ratio"], 3) == float(fig9.group(2))


def _anchor(heading: str) -> str:
    """GitHub's anchor for a Markdown heading: lower case, punctuation dropped, spaces to -."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def test_the_docs_links_resolve():
    """Every relative link in README.md and docs/measured.md names a file that exists, and every
    in-page link of docs/measured.md's contents names one of its headings."""
    root = README.parent
    for doc in (README, root / "docs" / "measured.md"):
        text = doc.read_text(encoding="utf-8")
        headings = {_anchor(h) for h in re.findall(r"^#+ (.+)$", text, re.M)}
        links = re.findall(r"\]\(([^)\s]+)\)", text)
        assert links, doc
        for link in links:
            if link.startswith(("http://", "https://")):
                continue
            if link.startswith("#"):
                assert link[1:] in headings, (doc.name, link)
            else:
                assert (doc.parent / link).exists(), (doc.name, link)
