"""Test configuration shared by the whole suite.

Hypothesis profiles: ``ci`` (the default under scripts/test.sh) is derandomized with a bounded number
of examples so that every run is reproducible; ``dev`` explores more; select with
HYPOTHESIS_PROFILE=dev.
"""

import os

from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci", derandomize=True, max_examples=60, deadline=None, print_blob=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("dev", max_examples=300, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
