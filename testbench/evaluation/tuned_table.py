"""The tuned leaderboard's table (``docs/tuned/leaderboard.json`` -> markdown): the README block and
``leaderboard.md`` (:mod:`testbench.application.tuned_board` computes the JSON)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any


def verdict(entry: Mapping[str, Any]) -> str:
    """``better`` / ``worse`` / ``tie or inconclusive`` of the tuned ACF against the tuned CF."""
    ci = entry["acf_minus_cf"]["ci95"]
    if ci is None:
        return "inconclusive"
    if ci[1] < 0:
        return "ACF better"
    if ci[0] > 0:
        return "ACF worse"
    return "not distinguishable"


def readme_table(doc: Mapping[str, Any]) -> list[str]:
    """Held-out tilt RMSE (deg) per preset of every filter tuned (untuned beside), the best one, and
    the verdict on the ACF at its best."""
    from testbench.evaluation.formatting import fmt

    def m(e: Mapping[str, Any]) -> str:
        return fmt(e["mean"], 3)

    presets = list(doc["presets"])
    rows = [
        (f"`{n}` tuned (untuned)", lambda c, n=n: f"{m(c[n]['held_tuned'])} ({m(c[n]['held_default'])})")
        for n in doc["ranges"]
    ]
    rows += [
        ("best at its best", lambda c: f"`{c['best']}`"),
        (
            "tuned `acf` - tuned `cf` [95 % CI]",
            lambda c: (
                f"{fmt(c['acf_minus_cf']['mean'], 3)} [{fmt(c['acf_minus_cf']['ci95'][0], 3)}, "
                f"{fmt(c['acf_minus_cf']['ci95'][1], 3)}]: {verdict(c)}"
            ),
        ),
    ]
    out = ["| held-out tilt RMSE (deg) | " + " | ".join(f"`{p}`" for p in presets) + " |"]
    out.append("|" + "---|" * (len(presets) + 1))
    for label, f in rows:
        out.append(f"| {label} | " + " | ".join(f(doc["presets"][p]) for p in presets) + " |")
    return out


__all__ = ["readme_table", "verdict"]
