"""Print the tuning studies' trials as they stand, from their journals (a study's ``trials.md`` is only written when
a process of it finishes, and a journal that a queue is still running is the only place its finished trials are):
one markdown row per trial with its success at every evaluation, its seconds and its parameters.

    python benchmarks/studies/manipulation/trials.py benchmarks/studies/manipulation/tuning [--env scene-play-v0]
"""

import argparse
import pathlib
import sys

from sb3_nfhiql.tune.engines import journal_storage, require
from sb3_nfhiql.tune.report import trial_rows

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("tuning", type=pathlib.Path, help="tune.sh's OUT (holds optuna/ALGO-ENV/journal.log)")
parser.add_argument("--env", default=None, help="only the studies of this env (their names end with it)")
args = parser.parse_args()

optuna = require("optuna")  # after the arguments: --help works without the extra
optuna.logging.set_verbosity(optuna.logging.WARNING)
journals = sorted((args.tuning / "optuna").glob("*/journal.log"))
if args.env:
    journals = [j for j in journals if j.parent.name.endswith("-" + args.env)]
if not journals:
    sys.exit(f"trials.py: error: no study journal under {args.tuning / 'optuna'} (tuning: expected tune.sh's OUT)")

print("| study | trial | state | success at each evaluation | seconds | parameters |")
print("|---|---|---|---|---|---|")
for journal in journals:
    store = journal_storage(journal)
    for name in optuna.get_all_study_names(store):
        study = optuna.load_study(study_name=name, storage=store)
        rows = trial_rows(study)
        # By number, not zipped with the rows: a queue may append a trial to the journal between the two reads.
        evaluations = {t.number: t.intermediate_values for t in study.get_trials(deepcopy=False)}
        for row in rows:
            evals = " / ".join(f"{v:.0%} at {s // 1000}k" for s, v in sorted(evaluations[row["trial"]].items()))
            params = ", ".join(f"{k.removeprefix('param:')} {f'{v:.3g}' if isinstance(v, float) else v}"
                               for k, v in row.items() if k.startswith("param:"))
            notes = [f"retry of {row['retry_of']}"] if "retry_of" in row else []
            notes += ["the entry itself"] if "entry" in row else []
            print(f"| {name} | {row['trial']}{' (' + ', '.join(notes) + ')' if notes else ''} | {row['state']} "
                  f"| {evals or '-'} | {row['seconds'] or '-'} | {params or '-'} |")
