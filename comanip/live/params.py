"""The parameters a person tunes while the robot runs: validated as scenario values, taken at the next STOP.

:data:`LIVE_PARAMETERS` names them (the viewer's parameters panel shows these names): ``v0`` [m/s], ``eps_r``,
``eps_f`` [s], ``threshold_pos``, ``threshold_neg``, ``hysteresis`` [N] (the scenario keys
``controller.<name>``). :meth:`LiveParameters.set` validates a new value exactly as a scenario file's value is
(:meth:`Scenario.with_values`: the key's range and the rules between keys, e.g. ``v0 ≤ v_max``), then builds the
new controller in the caller's thread, reusing the running controller's gain schedule (the gains do not depend on
these parameters: no Riccati equation is solved), and hands it to the loop, which takes it at the next STOP
(:meth:`RealTimeLoop.replace_controller`). An invalid value raises and leaves everything as it was.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from collections.abc import Callable
from typing import Any

from comanip.exceptions import InvalidParameter
from comanip.scenario import Scenario

__all__ = ["LIVE_PARAMETERS", "LiveParameters"]

#: name → what it is (its scenario key is ``controller.<name>``)
LIVE_PARAMETERS: dict[str, str] = {
    "v0": "cruise speed V0 [m/s]",
    "threshold_pos": "force threshold of the positive sense [N]",
    "threshold_neg": "force threshold of the negative sense [N] (< 0)",
    "hysteresis": "hysteresis band of the thresholds [N]",
    "eps_r": "rise time [s]",
    "eps_f": "fall time [s]",
}


class LiveParameters:
    """The live parameters of a session.

    Args:
        scenario: the session's scenario (the values are validated against it and its rules).
        controller: the controller model running (its gain schedule and settings are kept).
        take: called with each new controller model (the loop's :meth:`replace_controller`).
    """

    def __init__(self, scenario: Scenario, controller: Any, take: Callable[[Any], None]) -> None:
        self.scenario = scenario
        self.controller = controller
        self._take = take
        self._lock = threading.Lock()

    def values(self) -> dict[str, float]:
        """The values in force (or waiting for the next STOP), as the controller resolved them."""
        otg = self.controller.params.otg
        th = otg.thresholds
        return {"v0": float(otg.v0), "threshold_pos": float(th.on_pos), "threshold_neg": float(th.on_neg),
                "hysteresis": float(th.hysteresis), "eps_r": float(otg.eps_r), "eps_f": float(otg.eps_f)}

    def set(self, values: dict[str, Any]) -> None:
        """Validate ``values`` (name → number), build the controller they describe and hand it to the loop.

        Raises:
            InvalidParameter: an unknown name, or a value that is not a finite number.
            ComanipError: the scenario's validation of a value (its range, a rule between keys) or of the
                controller's parameters; nothing is changed.
        """
        for name, value in values.items():
            if name not in LIVE_PARAMETERS:
                raise InvalidParameter(name, value, f"one of the live parameters {sorted(LIVE_PARAMETERS)}")
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise InvalidParameter(name, value, f"a finite number: the {LIVE_PARAMETERS[name]}")
        with self._lock:
            scenario = self.scenario.with_values({f"controller.{k}": float(v) for k, v in values.items()})
            model = self._rebuilt(scenario)
            self._take(model)
            self.scenario, self.controller = scenario, model

    def _rebuilt(self, scenario: Scenario) -> Any:
        """The running controller with the generator's parameters of ``scenario`` (its gains kept)."""
        from comanip.control.controller import ControllerModel
        from comanip.otg import Thresholds

        c = scenario.controller
        old = self.controller
        hysteresis = {} if c.hysteresis is None else {"hysteresis": c.hysteresis}
        otg = dataclasses.replace(old.params.otg, v0=c.v0, eps_r=c.eps_r, eps_f=c.eps_f, eps_switch=None,
                                  thresholds=Thresholds(on_pos=c.threshold_pos, on_neg=c.threshold_neg, **hysteresis))
        params = dataclasses.replace(old.params, otg=otg, schedule=old.schedule)
        return ControllerModel.build(old.arm, params, old.q0, backend=old.backend)
