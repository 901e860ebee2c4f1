"""Evaluation: env-unit policies, the paper's rollout protocol and its summary."""

from .policy import EnvPolicy
from .prompts import PromptedPolicy, PromptQueue, as_prompts
from .rollout import TEST_SEED_START, evaluate, protocol_summary, test_seeds, write_json

__all__ = ["TEST_SEED_START", "EnvPolicy", "PromptQueue", "PromptedPolicy", "as_prompts",
           "evaluate", "protocol_summary", "test_seeds", "write_json"]
