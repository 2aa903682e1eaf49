"""Shared fixtures: a tiny toy-world store made once per test session (the tests make their own data)."""

import os

os.environ.setdefault("OMP_NUM_THREADS", "2")

import numpy as np
import pytest
import torch

torch.set_num_threads(int(os.environ.get("DYNAMO_TEST_THREADS", "2")))


def make_toy_store(path, episodes=8, image_size=32, seed=0, views=1):
    from dynamo.data.writer import write_store
    from dynamo.envs.toy import STATE_NAMES, expert_episode

    def gen():
        for i in range(episodes):
            e = expert_episode(seed + i, image_size)
            fr = e["frames"]
            if views > 1:  # a second "camera": the same scene flipped left-right
                fr = np.concatenate([fr] + [fr[:, :, :, ::-1]] * (views - 1), axis=1)
            yield {"frames": fr, "state": e["state"], "action": e["action"]}

    return write_store(path, gen(), attrs={"env": "toy", "image_size": image_size, "state_names": STATE_NAMES})


@pytest.fixture(scope="session")
def toy_store(tmp_path_factory):
    return make_toy_store(tmp_path_factory.mktemp("toy") / "toy32", episodes=8, image_size=32)


@pytest.fixture(scope="session")
def toy_store_2v(tmp_path_factory):
    return make_toy_store(tmp_path_factory.mktemp("toy2v") / "toy32_2v", episodes=6, image_size=32, views=2)
