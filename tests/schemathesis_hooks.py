"""schemathesis hooks of the OpenAPI check (``tests/test_service_api.py``), loaded through
``SCHEMATHESIS_HOOKS``.

The coverage phase enumerates every case the schema defines; for ``POST /studies`` (the nested study
spec) that is about 12 000 requests, 96 % of the run, most of them repeats of one scenario with another
subset of optional properties (146 × "Object with valid 'track' value: Object with all required and a
subset of optional properties"). The filter keeps, of the request-body cases, the first one of every
distinct scenario (its operation, generation mode, scenario, description and media type): every
boundary value, wrong type, missing field and extra property of every field of the body is still sent
once (12 138 -> about 3 370 cases). Every other case (path, query and header parameters, unexpected
methods, every case of every other operation, the fuzzing and stateful phases) is sent as before.
"""

import schemathesis
from schemathesis.core.parameters import ParameterLocation
from schemathesis.generation.meta import CoveragePhaseData

_seen: set[tuple] = set()


def coverage_key(case) -> tuple | None:
    """What makes a coverage-phase request-body case distinct (None for every other case: all kept)."""
    meta = case.meta
    data = meta.phase.data if meta is not None else None
    if not isinstance(data, CoveragePhaseData) or data.parameter_location != ParameterLocation.BODY:
        return None
    return case.operation.label, meta.generation.mode, data.scenario, data.description, data.parameter


@schemathesis.hook
def filter_case(context, case):
    key = coverage_key(case)
    if key is None:
        return True
    if key in _seen:
        return False
    _seen.add(key)
    return True
