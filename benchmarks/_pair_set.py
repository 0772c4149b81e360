"""The rolled-query pair set of the roll diagnostics (``loss_probe.py``, ``roll_framing.py``).

The same pairs as ``benchmarks/oracle_accuracy.py`` draws for the same ``--objects``, ``--queries``,
``--seed`` and ranges, with the roll sets' ranges as defaults (references 5–45° up, queries −45–75°,
rolls −45–45°; ``benchmarks/results/roll/``). Object names are passed as given: the oracle's
``load_mesh`` resolves ``pybullet:PATH`` and ``procedural:SEED``.
"""

from __future__ import annotations

import argparse

from gen2sm.data.pairs import SyntheticPair, synthetic_pairs


def add_pair_set_arguments(p: argparse.ArgumentParser) -> None:
    """Add ``--objects`` (required), ``--queries``, ``--seed`` and the three ranges to ``p``."""
    p.add_argument("--objects", nargs="+", required=True)
    p.add_argument("--queries", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--reference-elevation", type=float, nargs=2, default=(5.0, 45.0))
    p.add_argument("--query-elevation", type=float, nargs=2, default=(-45.0, 75.0))
    p.add_argument("--query-roll", type=float, nargs=2, default=(-45.0, 45.0))


def pair_set(args: argparse.Namespace) -> list[SyntheticPair]:
    """The pairs of parsed :func:`add_pair_set_arguments` arguments (:func:`gen2sm.data.pairs.synthetic_pairs`)."""
    return synthetic_pairs(list(args.objects), args.queries, seed=args.seed, reference_elevation=tuple(args.reference_elevation),
                           query_elevation=tuple(args.query_elevation), query_roll=tuple(args.query_roll))
