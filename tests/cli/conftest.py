"""The command lines' tests run on the run loop's stand-in envs (`tests.train.conftest`)."""

from tests.train.conftest import fake_env_cls, patch_build_env, patch_outcome_env  # noqa: F401
