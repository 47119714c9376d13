import pytest

from mjxevo.body.modules import ModuleType as T
from mjxevo.body.tree import Body, build_body


def golden_body() -> Body:
    """SPEC §1.9: core; FRONT = hinge(0) carrying a brick(0); LEFT = hinge(pi/2); BACK = brick(0)
    whose FRONT = hinge(0). Slots: core front 0, right 1, back 2, left 3."""
    return build_body(
        [
            (T.CORE, -1, -1, 0),
            (T.HINGE, 0, 0, 0),  # 1: front hinge
            (T.HINGE, 0, 3, 1),  # 2: left hinge, rotated
            (T.BRICK, 0, 2, 0),  # 3: back brick
            (T.BRICK, 1, 0, 0),  # 4: brick on the front hinge
            (T.HINGE, 3, 0, 0),  # 5: hinge on the back brick's front
        ]
    )


@pytest.fixture
def golden() -> Body:
    return golden_body()


@pytest.fixture(autouse=True, scope="session")
def _engine_programs_on_a_gpu_backend_too():
    """On a GPU backend the engine's defaults send small template groups, and so nearly every test's
    one-body call, to C MuJoCo, and the tests of its programs would compare C MuJoCo with itself.
    Tests of that offload set `cpu_below` / `cpu_group_episodes` / `cpu_group_share` themselves. (On
    CPU all are 0.)
    Session-scoped, so that the module-scoped engine fixtures, set up first, see it too."""
    from mjxevo.sim import engine

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(engine, "DEFAULT_GPU_CPU_BELOW", 0)
        mp.setattr(engine, "DEFAULT_GPU_CPU_GROUP_EPISODES", 0)
        mp.setattr(engine, "DEFAULT_GPU_CPU_GROUP_SHARE", 0.0)
        yield
