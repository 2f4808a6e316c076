"""Hypothesis profiles, and the figure layout check. Under CI (``CI=true``) the examples are
derandomized, so a green run stays green; locally every run explores new examples.
``HYPOTHESIS_PROFILE=debug`` skips shrinking to show a failure fast."""

import os

from hypothesis import Phase, settings

settings.register_profile("default", print_blob=True)
settings.register_profile("ci", print_blob=True, derandomize=True, database=None)
settings.register_profile(
    "debug", phases=[Phase.explicit, Phase.reuse, Phase.generate], print_blob=True
)
settings.load_profile(
    os.environ.get("HYPOTHESIS_PROFILE", "ci" if os.environ.get("CI") == "true" else "default")
)

# every figure a test writes, in this process or a command it starts, is checked for layout
# defects (cpgtool.figures.layout_check): a text cut, texts overlapping, a legend over the
# data, a curve leaving its axes without a note
os.environ.setdefault("CPGTOOL_FIGURE_CHECK", "1")
