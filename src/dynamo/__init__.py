"""dynamo: in-domain dynamics pretraining (DynaMo) for visuo-motor control.

The flow (see README): simulator or importer -> EpisodeStore -> Trainer(Objective) -> frozen encoder
-> embedding cache -> policy -> rollout harness -> reports.
"""

__version__ = "0.1.0"


class DynamoError(Exception):
    """A user-facing error: the CLI prints its message on one line and exits non-zero."""


def load_policy(path):
    """Deployable policy (encoder + head) from a policy folder: see dynamo.policies.deploy."""
    from dynamo.policies.deploy import load_policy as _load

    return _load(path)
