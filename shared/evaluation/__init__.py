"""Evaluation of the recogniser: metrics, baselines, data sets and the harness.

``metrics`` and ``baselines`` are pure functions over arrays; ``thor`` and ``synthetic`` build
labelled walks; ``harness`` runs the engine and the baselines on them; ``suite`` and ``report``
make the two suites and their Markdown / JSON / PNG output (see ``docs/evaluation.md``).
"""
