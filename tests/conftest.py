"""Test-suite configuration.

Hypothesis runs derandomized by default, so that every machine (and CI) runs the same
examples and a green suite stays green; ``HYPOTHESIS_PROFILE=random python -m pytest``
draws new examples (and keeps any failure in the local example database).
"""

import os

from hypothesis import settings

settings.register_profile("flexkin", derandomize=True, deadline=None)
settings.register_profile("random", derandomize=False, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "flexkin"))
