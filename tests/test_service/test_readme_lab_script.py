"""The README's "From a lab script" block, run as written against ``daq serve`` (a real process).

The block is taken from README.md (the code after ``<!-- lab-script -->``), so the README
cannot drift from what works.  It ends after the first change ``watch()`` sees: once it says
it is waiting, this test makes changes (an exclusion, then its undoing, ...) until it exits.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest
from sqlalchemy.orm import Session

from daq.store import make_engine
from tests.test_service.factories import janssen_campaign
from tests.test_service.livesrv import free_port

ROOT = Path(__file__).resolve().parents[2]
TOKEN = "readme-t0ken"
DEADLINE_S = 120.0  # guards against hanging (a cold OSL fit included), not speed requirements


def readme_script() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    found = re.search(r"<!-- lab-script -->\n```python\n(.*?)```", text, re.S)
    assert found, "README.md has no <!-- lab-script --> python block"
    return found.group(1)


def run_readme_script(db_url: str, workdir: Path) -> tuple[str, int]:
    """Serve ``db_url`` with ``daq serve``, run the README's block against it; return its output and the runs before."""
    engine = make_engine(db_url)
    with Session(engine) as session:
        n_before = len(janssen_campaign(session, m_inf_g=60.0, masses_g=(10, 25, 50, 100, 150))) * 3
        session.commit()
    engine.dispose()
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    env = {**os.environ, "SILOLAB_TOKEN": TOKEN, "SILOLAB_URL": base}
    server = subprocess.Popen([sys.executable, "-m", "daq", "serve", "--port", str(port), "--db", db_url,
                               "--log-level", "warning"], env=env, stderr=subprocess.PIPE, text=True)
    script = workdir / "lab_script.py"
    script.write_text(readme_script(), encoding="utf-8")
    try:
        _wait_for(base, server)
        lab = subprocess.Popen([sys.executable, "-u", str(script)], env=env, cwd=workdir, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
        lines: list[str] = []
        waiting = threading.Event()

        def read() -> None:
            assert lab.stdout is not None
            for line in lab.stdout:
                lines.append(line)
                if line.startswith("waiting for the next change"):
                    waiting.set()

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        deadline = time.monotonic() + DEADLINE_S
        while not waiting.is_set() and lab.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        excluded = False
        while lab.poll() is None and time.monotonic() < deadline:  # its stream may open after its print
            verb = "include" if excluded else "exclude"
            httpx.post(f"{base}/runs/1/{verb}", json={"reason": "readme test"},
                       headers={"Authorization": f"Bearer {TOKEN}"}, timeout=30).raise_for_status()
            excluded = not excluded
            with_deadline = time.monotonic() + 1.0
            while lab.poll() is None and time.monotonic() < with_deadline:
                time.sleep(0.05)
        if lab.poll() is None:
            lab.kill()
        _, err = lab.communicate(timeout=30)
        reader.join(10)
        assert lab.returncode == 0, err
    finally:
        server.terminate()
        server.communicate(timeout=30)
    return "".join(lines), n_before


def _wait_for(base: str, server: subprocess.Popen) -> None:
    deadline = time.monotonic() + DEADLINE_S
    while time.monotonic() < deadline and server.poll() is None:
        try:
            if httpx.get(f"{base}/health", timeout=2).status_code == 200:
                return
        except httpx.TransportError:
            time.sleep(0.1)
    raise AssertionError("daq serve did not answer /health")


def check_output(out: str, n_before: int) -> None:
    assert re.search(rf"^run \d+: 2 steps; {n_before + 1} runs in the store$", out, re.M), out
    assert re.search(r"^janssen \d\.\d+ \{'m_inf_g': \(", out, re.M), out
    assert re.search(r"^osl ", out, re.M), out
    for mass in ("50", "150"):  # M_e, then its standard error from the fit's covariance and how it was obtained
        assert re.search(rf"^{mass}\.0 \d+\.\d+ \d+\.\d+(e-\d+)? delta_method$", out, re.M), out
    assert re.search(r"^422 density_g_cm3 density_g_cm3: .*30", out, re.M), out
    assert re.search(r"^the store changed; the results are now generation \d+$", out, re.M), out


@pytest.mark.slow
def test_the_readme_lab_script_runs_against_daq_serve(tmp_path):
    out, n_before = run_readme_script(f"sqlite:///{tmp_path / 'silolab.db'}", tmp_path)
    check_output(out, n_before)
