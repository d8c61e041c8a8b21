import os

import matplotlib
from hypothesis import settings

matplotlib.use("Agg")

# The same examples on every run (a hash of each test seeds Hypothesis), as every seeded test
# here: a property that fails does so on every machine and every run, never once in a while.
# HYPOTHESIS_PROFILE=explore draws new examples each run, to look for failures on purpose.
settings.register_profile("fleetform", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "fleetform"))
