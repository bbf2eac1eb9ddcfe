"""The built images (make compose-test builds them) run as a non-root user that can write /out. Skipped
where no Docker-compatible engine answers or an image is missing: make test needs no containers."""
import shutil
import subprocess

import pytest

ROLES = ("router", "control", "vehicle_io", "perception", "sim", "mission")


def docker(*argv, timeout=60):
    return subprocess.run(["docker", *argv], capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def engine():
    if shutil.which("docker") is None or docker("info", timeout=20).returncode != 0:
        pytest.skip("no Docker-compatible engine answers")


@pytest.mark.parametrize("role", ROLES)
def test_image_runs_as_a_user_who_owns_out(engine, role):
    image = f"localhost/skyservo/{role}:latest"
    if docker("image", "inspect", image).returncode != 0:
        pytest.skip(f"no {image} (make compose-test builds it)")
    r = docker("run", "--rm", "--entrypoint", "sh", image, "-c", "id -u; touch /out/probe && echo writable")
    assert r.returncode == 0, r.stderr
    uid, writable = r.stdout.split()
    assert uid != "0" and writable == "writable", (role, r.stdout)
