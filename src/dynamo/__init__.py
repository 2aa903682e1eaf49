"""dynamo: in-domain dynamics pretraining (DynaMo) for visuo-motor control.

The flow (see README): simulator or importer -> EpisodeStore -> Trainer(Objective) -> frozen encoder
-> embedding cache -> policy -> rollout harness -> reports.

This root module only re-exports, lazily: nothing inside the package imports it.
"""

from dynamo.version import __version__  # noqa: F401

__all__ = ["DynamoError", "load_policy"]


def __getattr__(name):
    if name == "DynamoError":
        from dynamo.errors import DynamoError

        return DynamoError
    if name == "load_policy":
        from dynamo.policies.deploy import load_policy

        return load_policy
    raise AttributeError(f"module 'dynamo' has no attribute {name!r}")
