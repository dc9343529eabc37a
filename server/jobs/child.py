"""`python -m server.jobs.child JOB_ID WORKER ATTEMPT LEASE_S PARENT_PID`: one job, then exit.

The database URL comes in the environment (`VOYAGEUR_JOB_DATABASE_URL`), not the command
line, where `ps` would show its password.
"""

from __future__ import annotations

import os
import sys

from server.jobs.lifetime import die_with_parent

ENV_URL = "VOYAGEUR_JOB_DATABASE_URL"


def main(argv: list[str]) -> int:
    job_id, worker, attempt, lease_s, parent = argv
    die_with_parent(int(parent))
    from server.jobs.runner import execute

    execute(os.environ[ENV_URL], int(job_id), worker, int(attempt), float(lease_s))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
