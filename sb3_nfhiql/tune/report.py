"""What a study leaves in its folder: ``best.yml`` (a zoo_configs entry ``ENV@tuned``), ``trials.csv`` and
``trials.md`` (one row per trial), and Optuna's optimisation-history and parameter-importance plots as PNG.

Everything is rebuilt from the study itself (its trials and the user attributes :func:`optimize` stores), so any
process attached to a shared study writes the same files.
"""

from __future__ import annotations

import csv
import json
import pathlib
import warnings
from typing import Any

import yaml

from sb3_nfhiql.tune.spaces import get_space, tuned_entry
from sb3_nfhiql.tune.studies import is_entry_trial

TUNED_PRESET = "tuned"


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return "" if value is None else str(value)


def trial_rows(study: Any) -> list[dict[str, Any]]:
    """One plain row per trial: number, state, success, steps reached, seconds, evaluation seed, parameters, error.

    :param study: an ``optuna.Study``
    """
    rows = []
    for t in study.get_trials(deepcopy=False):
        steps = max(t.intermediate_values, default=None)
        seconds = None
        if t.datetime_complete and t.datetime_start:
            seconds = (t.datetime_complete - t.datetime_start).total_seconds()
        rows.append({
            "trial": t.number,
            "state": t.state.name,
            "success": t.value,
            "steps": steps,
            "seconds": None if seconds is None else round(seconds, 1),
            "eval_seed": t.user_attrs.get("eval_seed"),
            **{f"param:{k}": v for k, v in sorted(t.params.items())},
            **({"retry_of": t.user_attrs["retry_of"]} if "retry_of" in t.user_attrs else {}),
            **({"entry": "the entry itself"} if is_entry_trial(t) else {}),
            "error": t.user_attrs.get("error"),
        })
    return rows


def _cell(value: Any) -> Any:
    """A CSV cell a spreadsheet shows as text: one starting with ``= + - @`` (or a tab / carriage return) would be
    a formula, and a trial's error text quotes user input, so it gets a leading apostrophe (OWASP's advice)."""
    if isinstance(value, str) and value[:1] in ("=", "+", "-", "@", "\t", "\r"):
        return "'" + value
    return value


def write_trials(study: Any, folder: pathlib.Path) -> tuple[pathlib.Path, pathlib.Path]:
    """``trials.csv`` and ``trials.md`` in ``folder``.

    :param study: an ``optuna.Study``
    :param folder: the study folder
    """
    rows = trial_rows(study)
    columns: list[str] = []
    for row in rows:
        columns += [k for k in row if k not in columns]
    columns = [c for c in columns if c != "error"] + ["error"]  # the long one last
    csv_path, md_path = folder / "trials.csv", folder / "trials.md"
    with open(csv_path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        writer.writerows([{k: _cell(v) for k, v in row.items()} for row in rows])
    header = [c.removeprefix("param:") for c in columns]
    lines = [f"Study `{study.study_name}`: {len(rows)} trials, objective = OGBench success rate (higher is better)", "",
             "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        lines.append("| " + " | ".join(_fmt(row.get(c)).replace("|", "/") for c in columns) + " |")
    md_path.write_text("\n".join(lines) + "\n")
    return csv_path, md_path


def best_trial(study: Any) -> Any | None:
    """The completed trial of highest success, or None before any trial completed.

    :param study: an ``optuna.Study``
    """
    from optuna.trial import TrialState

    done = [t for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)) if t.value is not None]
    return max(done, key=lambda t: (t.value, -t.number), default=None)


def write_best(study: Any, folder: pathlib.Path) -> pathlib.Path | None:
    """``best.yml``: the best trial as a zoo_configs entry ``ENV@tuned`` (None when no trial completed).

    :param study: an ``optuna.Study`` made by :func:`sb3_nfhiql.tune.optimize.optimize`
    :param folder: the study folder
    """
    import optuna

    best = best_trial(study)
    if best is None:
        return None
    attrs = study.user_attrs
    algo, env_id = attrs["algo"], attrs["env_id"]
    sampled = {} if is_entry_trial(best) else get_space(algo, attrs.get("space", "reference"))(
        optuna.trial.FixedTrial(best.params))
    entry = tuned_entry(json.loads(attrs["base_entry"]), sampled)
    # The budget the trial was measured at; longer runs may want another learning rate schedule, not other values.
    entry["n_timesteps"] = int(attrs["n_timesteps"])
    header = (
        f"# Best trial of study {study.study_name!r}: trial {best.number}, success {best.value:.3f} "
        f"({attrs.get('eval_episodes')} episodes per task, {attrs['n_timesteps']} gradient steps, base entry "
        f"{attrs.get('entry')!r}).\n# Paste into zoo_configs/{algo}.yml and train with "
        f"`sb3-nfhiql train --algo {algo} --env {env_id} --preset {TUNED_PRESET}`.\n"
    )
    path = folder / "best.yml"
    path.write_text(header + yaml.safe_dump({f"{env_id}@{TUNED_PRESET}": entry}, sort_keys=True, width=10_000))
    return path


def write_plots(study: Any, folder: pathlib.Path) -> list[str]:
    """``history.png`` and ``importance.png`` through ``optuna.visualization.matplotlib`` (no plotly).

    :param study: an ``optuna.Study``
    :param folder: the study folder
    :return: notes on plots that were skipped
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from optuna.trial import TrialState
    from optuna.visualization import matplotlib as oplt

    notes = []
    completed = len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # both functions are marked experimental
        if completed == 0:
            notes.append("history.png skipped: no completed trial yet")
        else:
            ax = oplt.plot_optimization_history(study, target_name="success")
            ax.figure.savefig(folder / "history.png", dpi=110, bbox_inches="tight")
            plt.close(ax.figure)
        if completed < 2:
            notes.append(f"importance.png skipped: parameter importance needs >= 2 completed trials, found {completed}")
        else:
            try:
                ax = oplt.plot_param_importances(study, target_name="success")
            except (ValueError, RuntimeError, ZeroDivisionError) as exc:  # e.g. every trial with the same success
                notes.append(f"importance.png skipped: {type(exc).__name__}: {exc}")
            else:
                ax.figure.savefig(folder / "importance.png", dpi=110, bbox_inches="tight")
                plt.close(ax.figure)
    return notes


def write_study_outputs(study: Any, folder: pathlib.Path) -> list[str]:
    """All of the above into ``folder``; returns one line per file written or skipped.

    :param study: an ``optuna.Study`` made by :func:`sb3_nfhiql.tune.optimize.optimize`
    :param folder: the study folder
    """
    folder.mkdir(parents=True, exist_ok=True)
    lines = [f"Trials: {p}" for p in write_trials(study, folder)]
    best = write_best(study, folder)
    lines.append(f"Best entry: {best}" if best else "best.yml skipped: no completed trial yet")
    lines += write_plots(study, folder)
    lines += [f"Plot: {folder / name}" for name in ("history.png", "importance.png") if (folder / name).exists()]
    return lines
