"""A small campaign, in this process: ``python campaign.py [OUT_DIR]``.

Three seeds of the supervisor's candidate bank on the paper's scenario (2 s each, the native
engine). ``workers=1`` runs them here, with no cluster; leave it out to use one worker process
per core (a Dask ``LocalCluster``), or pass ``scheduler="tcp://host:8786"`` for a cluster.
The same spec runs from the command line: ``auvcosim campaign seeds.toml --workers 1``.
Needs the ``campaign`` extra (``pip install 'auvcosim[campaign]'``).
"""

import sys
from pathlib import Path

from auvcosim.campaign import CampaignOptions, run
from auvcosim.packaged import system

out = Path(sys.argv[1] if len(sys.argv) > 1 else "build/seeds")
out.mkdir(parents=True, exist_ok=True)
spec = out / "seeds.toml"
spec.write_text(f'''title = "Three candidate banks"
system = "{system().as_posix()}"
engine = "native"
stop_time = 2.0

[grid]
"supervisor.seed" = [1, 2, 3]
''')
result = run(spec, CampaignOptions(workers=1), output_dir=out / "campaign")
for row in result.rows:
    print(f"seed {row['supervisor.seed']}: {row['status']}, selected {row['selected']}, "
          f"settle(0.1 m) {row['settle_time_0_1m']} s")
print(f"wrote {result.output_dir / 'runs.csv'} and {result.output_dir / 'index.html'}")
