"""The floor of any command that runs numba code: import numpy and numba, then call one
trivial function that numba compiled and cached before (bench/bench_startup.py times it).

Its first call sets up what every cached call needs first: numba's typing and target
registries (among them ``numba.np.arraymath``, whose BLAS check imports all of scipy.linalg)
and the load of the cached machine code.  ``import numpy, numba`` does none of that.
"""

import numba
import numpy as np


@numba.njit(cache=True)
def total(x):
    return x.sum()


if __name__ == "__main__":
    total(np.zeros(3))
