import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(scope="session")
def v1():
    from superball.model import builtin

    return builtin("superball-v1")
