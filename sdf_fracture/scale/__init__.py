"""Scale: pre-fracture whole asset libraries in batches, on local worker
processes or a Ray cluster (``batch.py``; ``local.py`` and ``cluster.py``
are the two pools), and one huge object split across workers by groups of
cells (``split.py``).  Ray is optional (``pip install sdf_fracture[cluster]``)
and imported only when a batch asks for a cluster."""

from .batch import OUTPUTS, BatchReport, Job, fracture_batch, load_manifest, run_job
from .split import fracture_split

__all__ = ["OUTPUTS", "BatchReport", "Job", "fracture_batch", "fracture_split", "load_manifest", "run_job"]
