"""Upper bounds on the sizes the predictors accept, in a module free of numpy and torch so that
the command line's ``--help`` can quote them without loading either."""

from __future__ import annotations

#: The most filtered samples per state the study protocol records (6 states x 1,000,000 are
#: 3 x 10^5 simulated periods at the defaults: hours of recording, a few hundred MB of data).
MAX_SAMPLES_PER_STATE = 1_000_000
