"""``riskloco study risk`` under its former name: the dose-response study now lives in the
package :mod:`riskloco.studies.risk` (runs, evaluation, summary, screen, report, study);
this module re-exports its public names (its ``__all__``, not a second list of them) so that
``riskloco.studies.dose_response.X`` keeps working."""

from __future__ import annotations

from riskloco.studies import risk as _risk
from riskloco.studies.risk import *  # noqa: F403 - the package's __all__, re-exported

__all__ = list(_risk.__all__)
