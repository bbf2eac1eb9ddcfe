"""The README is the newcomer's map: its layout table must name every folder of the repository and
only folders that exist, it must stay short, and no link, path or `python -m` module named in it or
in docs/*.md may point at something that was moved or removed."""
import glob
import itertools
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
README = ROOT / "README.md"
PAGES = [README, *sorted((ROOT / "docs").glob("*.md"))]
MAX_README_LINES = 300
# paths in the pages that start with one of these are the repository's own
TOP = ("common", "services", "sim_bridge", "deploy", "tests", "docs", "models", "scenes")


def tracked_folders() -> set[str]:
    """Every folder holding a file git tracks (its parents too), but dotfolders and __pycache__."""
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    folders = set()
    for path in filter(None, out.split("\0")):
        parts = path.split("/")[:-1]
        folders.update("/".join(parts[:i]) for i in range(1, len(parts) + 1))
    return {f for f in folders if not any(p.startswith(".") or p == "__pycache__" for p in f.split("/"))}


def layout_folders() -> list[str]:
    """The first cell of each row of the README's `## Layout` table: `folder/`."""
    m = re.search(r"^## Layout\n(.*?)(?=^## |\Z)", README.read_text(encoding="utf-8"), re.S | re.M)
    assert m, "README.md has no '## Layout' section"
    return re.findall(r"^\| `([^`]+)/` \|", m.group(1), re.M)


def test_the_layout_names_every_folder():
    missing = sorted(tracked_folders() - set(layout_folders()))
    assert not missing, f"README.md '## Layout' lacks a row `folder/` for: {missing}"


def test_every_folder_the_layout_names_exists():
    named = layout_folders()
    assert named, "no `folder/` rows found in the README's layout"
    assert len(named) == len(set(named)), "a folder has two rows in the README's layout"
    tracked = tracked_folders()  # a folder only this checkout has is gone in a fresh clone
    gone = [f for f in named if f not in tracked and not (f.startswith(".") and (ROOT / f).is_dir())]
    assert not gone, f"README.md '## Layout' names folders that do not exist: {gone}"


def test_the_readme_stays_short():
    n = len(README.read_text(encoding="utf-8").splitlines())
    assert n <= MAX_README_LINES, f"README.md has {n} lines (at most {MAX_README_LINES}: the rest goes into docs/)"


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: markup dropped, lower case, punctuation but - and _ removed."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading).replace("`", "").replace("*", "").strip().lower()
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def anchors(page: Path) -> set[str]:
    seen: dict[str, int] = {}
    out = set()
    for line in prose(page.read_text(encoding="utf-8")).splitlines():
        if m := re.match(r"#{1,6} (.+)", line):
            s = slug(m.group(1))
            out.add(f"{s}-{seen[s]}" if s in seen else s)
            seen[s] = seen.get(s, 0) + 1
    return out


def prose(text: str) -> str:
    """The page without its fenced code blocks (a `#` there is a shell comment, not a heading)."""
    return re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)


def code(text: str) -> list[str]:
    """The text of every fenced block, indented block and inline code span."""
    fenced = re.findall(r"^```[^\n]*\n(.*?)^```", text, re.S | re.M)
    rest = prose(text)
    indented = re.findall(r"^(?:    .*\n)+", rest, re.M)
    return fenced + indented + re.findall(r"`([^`]+)`", rest)  # a span may wrap onto the next line


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_points_at_a_file_and_heading(page):
    text = re.sub(r"`[^`]+`", "", prose(page.read_text(encoding="utf-8")))
    bad = []
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"[a-z]+:", target):
            continue  # http:, https:, mailto:
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            bad.append(f"{target}: no such file")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            bad.append(f"{target}: no heading #{anchor} in {dest.relative_to(ROOT)}")
    assert not bad, f"{page.relative_to(ROOT)}: broken links: {bad}"


def expand(pattern: str) -> list[str]:
    """`a.{json,png}` -> a.json, a.png (what the pages write for a pair of files)."""
    m = re.search(r"\{([^{}]*)\}", pattern)
    if not m:
        return [pattern]
    return list(itertools.chain.from_iterable(
        expand(pattern[:m.start()] + alt + pattern[m.end():]) for alt in m.group(1).split(",")))


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_repository_path_and_module_named_exists(page):
    bad = []
    for snippet in code(page.read_text(encoding="utf-8")):
        for word in snippet.split():
            word = word.strip("()[],;:'\"").rpartition("=")[2]
            if not word.startswith(tuple(t + "/" for t in TOP)) or re.search(r"[<>$]|\.\.\.", word):
                continue
            if not (word.endswith("/") or "." in word.rpartition("/")[2]):
                continue  # a key expression (sim_bridge/event), not a file or folder
            bad += [path for path in expand(word) if not glob.glob(str(ROOT / path))]
        for module in re.findall(r"python -m (\S+)", snippet):
            module = module.strip("()[],;:'\"")
            if not re.fullmatch(r"\w+(\.\w+)*", module):
                continue  # a placeholder: python -m services.<name>
            base = ROOT / module.replace(".", "/")
            if module.split(".")[0] in TOP and not (base.with_suffix(".py").is_file()
                                                    or (base / "__main__.py").is_file()):
                bad.append(f"python -m {module}")
    assert not bad, f"{page.relative_to(ROOT)} names what is not in the repository: {sorted(set(bad))}"


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))
