"""Running many independent tasks (episodes) in worker processes, in order, with a progress bar.

pydrake diagrams, contexts and simulators do not pickle: a task carries a scenario (a plain
dataclass) and the worker builds its diagram itself.
"""

import multiprocessing
from typing import Callable, List, Sequence

from tqdm import tqdm


def parallel_map(function: Callable, tasks: Sequence, workers: int = 1, progress: bool = False,
                 desc: str = "", unit: str = "task", initializer: Callable | None = None) -> List:
    """``[function(t) for t in tasks]`` in order, in ``workers`` spawned processes when more than
    one, with a progress bar when ``progress``. ``function`` must be importable (module level)."""
    results = []
    with tqdm(total=len(tasks), desc=desc, unit=unit, disable=not progress) as bar:
        if workers > 1 and len(tasks) > 1:
            with multiprocessing.get_context("spawn").Pool(min(workers, len(tasks)), initializer=initializer) as pool:
                for result in pool.imap(function, tasks):
                    results.append(result)
                    bar.update()
        else:
            for task in tasks:
                results.append(function(task))
                bar.update()
    return results
