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
