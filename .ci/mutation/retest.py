"""Run given mutants of a cosmic-ray session (again) and store their results, in order.

    python retest.py SESSION TEST_COMMAND TIMEOUT JOB_ID...

Called by run.py from the scratch tree (cosmic-ray mutates paths relative to the working
directory): by --retry-survivors, so only the survivors are tested again, and by
--sample, so only a seeded sample of the pending mutants runs (`cosmic-ray exec` would
take every pending mutant, in an unseeded random order). Each result is stored as it
comes, so a run stopped midway keeps what it did.
"""

from __future__ import annotations

import sys

from cosmic_ray.mutating import mutate_and_test
from cosmic_ray.work_db import WorkDB, use_db


def main() -> None:
    session, command, timeout, *ids = sys.argv[1:]
    with use_db(session, WorkDB.Mode.open) as db:
        items = {item.job_id: item for item, _ in db.completed_work_items}
        items.update((item.job_id, item) for item in db.pending_work_items)
        for job_id in ids:
            item = items[job_id]
            db.set_result(job_id, mutate_and_test(item.mutations, command, float(timeout)))


if __name__ == "__main__":
    main()
