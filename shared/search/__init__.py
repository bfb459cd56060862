"""Batched, stateless tree search (MuZero pUCT and Gumbel MuZero) with mctx v0.0.71's semantics.

    from shared.search import RootFnOutput, SearchConfig, run_search, muzero_policy, gumbel_muzero_policy

See docs/search.md for the API, the semantics and how results are checked against mctx.
"""

from shared.search.config import SearchConfig, run_search
from shared.search.policies import gumbel_muzero_policy, muzero_policy
from shared.search.qtransforms import (
    CompletedByMixValue,
    MinMax,
    ParentAndSiblings,
    QTransform,
    make_qtransform,
)
from shared.search.types import PolicyOutput, RecurrentFn, RootFnOutput, SearchSummary

__all__ = [
    "CompletedByMixValue",
    "MinMax",
    "ParentAndSiblings",
    "PolicyOutput",
    "QTransform",
    "RecurrentFn",
    "RootFnOutput",
    "SearchConfig",
    "SearchSummary",
    "gumbel_muzero_policy",
    "make_qtransform",
    "muzero_policy",
    "run_search",
]
