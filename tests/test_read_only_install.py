"""A read-only install with no writable home imports and runs: numba's cache goes where it can be written.

The demo runs there in the default suite with its kernels as Python
(``NUMBA_DISABLE_JIT``), and the default suite compiles and caches one small
function there; the demo compiled, which compiles every kernel of the fresh
install (30-40 s of CPU), runs with the slow tests (``pytest -m slow``).

The package is installed (not editable) into a temporary folder that is then
made read-only: ``chmod a-w``, and, since root writes through that, a file
named ``__pycache__`` in each of its folders, where numba would put its cache.
HOME is a file, so no ``~/.cache`` can be made either.
"""

import os
import shutil
import stat
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from stickskid_ctrl import _jit

ROOT = Path(__file__).resolve().parents[1]


def _make_read_only(tree):
    for folder, dirs, files in os.walk(tree, topdown=False):
        for d in dirs:
            if d == "__pycache__":
                shutil.rmtree(Path(folder) / d)
        if Path(folder).name != "__pycache__" and any(f.endswith(".py") for f in files):
            (Path(folder) / "__pycache__").write_text("")  # no cache folder can be made here, even by root
    for folder, dirs, files in os.walk(tree):
        for name in dirs + files:
            p = Path(folder) / name
            p.chmod(p.stat().st_mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))
    Path(tree).chmod(0o555)


@pytest.fixture(scope="module")
def read_only_site():
    tmp = Path(tempfile.mkdtemp(prefix="stickskid-ro-"))
    src = tmp / "src"
    src.mkdir()
    shutil.copy(ROOT / "pyproject.toml", src)
    shutil.copy(ROOT / "README.md", src)
    shutil.copytree(ROOT / "stickskid_ctrl", src / "stickskid_ctrl",
                    ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
    site = tmp / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                    "--no-index", "--no-compile", "--target", str(site), str(src)],
                   check=True, capture_output=True)
    _make_read_only(site)
    yield tmp, site
    for folder, dirs, _ in os.walk(tmp):
        for d in dirs:
            (Path(folder) / d).chmod(0o755)
    tmp.chmod(0o755)
    shutil.rmtree(tmp, ignore_errors=True)


def _env(tmp, site):
    home = tmp / "home-is-a-file"
    home.write_text("")
    scratch = tmp / "scratch"
    scratch.mkdir(exist_ok=True)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "XDG_", "PYTHON"))}
    env.update(HOME=str(home), PYTHONPATH=str(site), TMPDIR=str(scratch), MPLCONFIGDIR=str(scratch / "mpl"))
    return env, scratch


CLI = "import sys; from stickskid_ctrl.cli import main; sys.exit(main())"
# a compiled function of the package, small enough to compile in a second
ONE_KERNEL = ("import stickskid_ctrl; from stickskid_ctrl.model.friction import stribeck; "
              "print(stickskid_ctrl._jit.CACHE[0], stribeck(0.0, 0.2, 0.25, 1e-3)); "
              "from stickskid_ctrl.cli import main; main(['--help'])")


def _check_cached_in_scratch(r, scratch, site):
    # one line says what the first compile does and where its result goes: the private scratch folder
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    cache = scratch / f"stickskid_ctrl-{uid}"
    assert r.stderr.count("compiling the simulation kernels") == 1 and f"cached in {cache}" in r.stderr, r.stderr
    assert list(cache.rglob("*.nbi")), "nothing was cached"
    assert not [p for p in site.rglob("*") if p.suffix in (".nbi", ".nbc", ".pyc")]  # the install is untouched


def test_read_only_install_imports_and_compiles(read_only_site):
    tmp, site = read_only_site
    env, scratch = _env(tmp, site)
    r = subprocess.run([sys.executable, "-c", ONE_KERNEL], env=env, cwd=scratch, capture_output=True, text=True,
                       timeout=600)  # a hang guard only: a loaded machine compiles 5x slower
    assert r.returncode == 0, r.stderr
    assert r.stdout.split()[:2] == ["redirected", "0.25"], r.stdout  # g(0) = mu_s, compiled and cached
    assert "stick-skid micropositioner toolkit" in r.stdout  # `stickskid --help`
    _check_cached_in_scratch(r, scratch, site)


def test_read_only_install_runs_the_demo_uncompiled(read_only_site):
    # the demo's whole path (import, both runs, the steps printed, the figures written) from the
    # read-only install with no writable home; its kernels run as Python (NUMBA_DISABLE_JIT), since
    # compiling them all costs 30-40 s of CPU (that run, compiled and cached, is the slow test below)
    tmp, site = read_only_site
    env, scratch = _env(tmp, site)
    env["NUMBA_DISABLE_JIT"] = "1"
    figs = scratch / "figs-uncompiled"
    r = subprocess.run([sys.executable, "-c", CLI, "demo", "--out", str(figs), "--sample-time", "2e-6"], env=env,
                       cwd=scratch, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    # the paper's steps (docs/model.md §10: about 37.5 nm and 75 urad a period) and both figures
    assert "linear: steps [37." in r.stdout and "angular: steps [" in r.stdout, r.stdout
    assert all((figs / f"fig14_{m}.png").stat().st_size > 10_000 for m in ("linear", "angular"))
    assert not [p for p in site.rglob("*") if p.suffix in (".nbi", ".nbc", ".pyc")]  # the install is untouched
    assert (tmp / "home-is-a-file").is_file()


@pytest.mark.slow  # compiles every kernel of a fresh install: 30-40 s of CPU
def test_read_only_install_runs_the_demo(read_only_site):
    tmp, site = read_only_site
    env, scratch = _env(tmp, site)
    scratch = scratch.parent / "scratch-demo"
    scratch.mkdir()
    env["TMPDIR"] = str(scratch)
    figs = scratch / "figs"
    r = subprocess.run([sys.executable, "-c", CLI, "demo", "--out", str(figs)], env=env, cwd=scratch,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "linear: steps [37." in r.stdout and (figs / "fig14_angular.png").stat().st_size > 10_000
    _check_cached_in_scratch(r, scratch, site)


def test_no_writable_place_turns_caching_off(tmp_path, monkeypatch):
    # package folders, home and temporary directory all unwritable: caching off, not an import error
    blocked = tmp_path / "blocked"
    blocked.write_text("")  # a file: nothing can be made below it
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.setenv("HOME", str(blocked))
    monkeypatch.setattr(_jit, "_PACKAGE", blocked)
    monkeypatch.setattr(tempfile, "tempdir", str(blocked))
    assert _jit._choose() == ("off", None)
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))  # the user's choice always wins
    assert _jit._choose() == ("user", str(tmp_path))
