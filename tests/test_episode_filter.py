"""One builder of episode filters, which the query command, the store's transitions reads and the
Minari export share: each condition given narrows the rows, and none given is no filter."""

import pyarrow as pa
import pytest

from orchestrator.store import episode_filter

EPISODES = pa.table(
    {
        "seed": pa.array([1, 2, 3, 4], pa.int64()),
        "margin": [0.2, 0.9, 1.5, 3.0],
        "accepted": [False, True, True, True],
        "settings_id": ["a", "a", "b", "a"],
    }
)


def seeds_chosen(**conditions) -> list[int]:
    return EPISODES.filter(episode_filter(**conditions))["seed"].to_pylist()


def test_no_condition_is_no_filter():
    assert episode_filter() is None and episode_filter(accepted=False) is None


@pytest.mark.parametrize(
    ("conditions", "seeds"),
    [
        ({"seeds": [4, 1, 1]}, [1, 4]),
        ({"seeds": []}, []),
        ({"min_margin": 0.9}, [2, 3, 4]),
        ({"accepted": True}, [2, 3, 4]),
        ({"settings_id": "a"}, [1, 2, 4]),
        ({"seeds": range(1, 4), "min_margin": 0.5, "accepted": True, "settings_id": "a"}, [2]),
    ],
    ids=["seeds", "no seeds", "margin", "accepted", "settings id", "all four"],
)
def test_each_condition_given_narrows_the_rows(conditions, seeds):
    assert seeds_chosen(**conditions) == seeds
