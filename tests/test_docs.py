"""The READMEs document the real interface: their parameter tables are generated from the nodes."""
import pathlib
import re
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
SRC = ROOT / "ros_ws" / "src"
PACKAGES = sorted(p for p in SRC.iterdir() if (p / "package.xml").is_file())


def test_parameter_files_and_readme_tables_are_generated_from_the_declarations():
    result = subprocess.run([sys.executable, str(ROOT / "tools" / "render_parameters.py"), "--check"],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


def test_ci_runs_exactly_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    assert "make test" in readme
    ci = (ROOT / ".ci" / "run").read_text()
    assert re.search(r"^exec make test$", ci, re.M)


def test_every_package_has_a_readme():
    missing = [p.name for p in PACKAGES if not (p / "README.md").is_file()]
    assert not missing, f"packages without a README.md: {missing}"


def test_each_package_readme_names_its_console_scripts_and_messages():
    """A package's README names every console script of its setup.py and every message of its msg/ folder."""
    unnamed = {}
    for package in PACKAGES:
        readme = package / "README.md"
        if not readme.is_file():
            continue  # test_every_package_has_a_readme names it
        setup = package / "setup.py"
        scripts = re.findall(r"[\"']([\w-]+)\s*=\s*[\w.]+:\w+[\"']", setup.read_text()) if setup.is_file() else []
        messages = [m.stem for m in sorted((package / "msg").glob("*.msg"))]
        text = readme.read_text()
        absent = [name for name in scripts + messages if f"`{name}`" not in text]
        if absent:
            unnamed[package.name] = absent
    assert not unnamed, f"README.md does not name (in backquotes): {unnamed}"


def _markdown_files():
    files = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    return files + [p / "README.md" for p in PACKAGES if (p / "README.md").is_file()]


def _anchors(path: pathlib.Path) -> set[str]:
    """Return the anchors GitHub gives the headings of a Markdown file (fenced code left out)."""
    anchors, fenced = set(), False
    for line in path.read_text().splitlines():
        if line.startswith("```"):
            fenced = not fenced
        elif not fenced and re.match(r"^#{1,6} ", line):
            title = line.lstrip("#").strip().lower()
            anchors.add(re.sub(r"[^\w\- ]", "", title).replace(" ", "-"))
    return anchors


def test_every_relative_link_of_the_documentation_resolves():
    """A link to a file of the repository names one that exists, and its #anchor a heading of that file."""
    broken = []
    for source in _markdown_files():
        text = re.sub(r"```.*?```", "", source.read_text(), flags=re.S)
        for target in re.findall(r"\]\(([^)\s]+)\)", text):
            if re.match(r"[a-z]+:", target):
                continue  # http(s), mailto: not checked offline
            file_part, _, anchor = target.partition("#")
            path = (source.parent / file_part).resolve() if file_part else source
            if not path.exists() or (anchor and anchor not in _anchors(path)):
                broken.append(f"{source.relative_to(ROOT)}: {target}")
    assert not broken, "broken links:\n" + "\n".join(broken)
