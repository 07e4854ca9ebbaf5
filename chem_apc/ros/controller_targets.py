"""The targets of a controller node: the one active source's topic, its messages checked
and split into CV setpoints and MV targets, and who owns them (a mixin of
:class:`~chem_apc.ros.controller_node.ControllerNode`, which sets ``model``, ``cv_names``,
``setpoints``, ``mv_targets`` and ``targets_received`` before it subscribes)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from std_msgs.msg import Float64MultiArray

from chem_apc.errors import MessageError
from chem_apc.models.plausibility import MEASUREMENT_MARGIN, READBACK_MARGIN, implausible
from chem_apc.ros import qos
from chem_apc.ros.messages import parse_named_array, parse_named_subset


class ControllerTargets:
    """Target handling of a controller node (see the module docstring)."""

    def _target_topic(self, source: str) -> str:
        return "setpoints" if source == "setpoints" else f"targets/{source}"

    def _subscribe_targets(self, source: str) -> None:
        if self._target_sub is not None:
            self.destroy_subscription(self._target_sub)
        self._target_source = source
        self._target_sub = self.create_subscription(
            Float64MultiArray, self._target_topic(source), self._on_targets, qos.SETPOINTS
        )

    def _on_targets(self, msg: Float64MultiArray) -> None:
        topic = self._target_topic(self._target_source)
        try:
            if self._target_source == "setpoints":
                sp, mvt = parse_named_array(msg, self.cv_names, topic), None
            else:
                sp, mvt = self._split_targets(parse_named_subset(msg, self._all_names(), topic))
        except MessageError as exc:
            self._refuse(str(exc))
            return
        problems = self.target_problems(sp, mvt)
        if problems:
            self._refuse(f"{topic}: targets refused ({'; '.join(problems)}); keeping the current")
            return
        self.setpoints = sp
        if mvt is not None:
            self.mv_targets = mvt
        self.targets_received = True
        writers = self.count_publishers(self._target_sub.topic_name)
        if writers > 1:
            self._refuse(
                f"{writers} publishers write '{self._target_sub.topic_name}': the targets are "
                "whichever came last; give each source its own 'targets/<source>' topic and "
                "pick one with 'target_source'"
            )

    def _targets_owner(self) -> str | None:
        """Why the operator may not set 'setpoints' now (the targets have another owner:
        'rto' or 'schedule', or a node publishing the active target topic), else None."""
        source = self._target_source
        if source == "operator":
            return None
        topic = self._target_sub.topic_name
        owners = sorted(
            f"{i.node_namespace.rstrip('/')}/{i.node_name}"
            for i in self.get_publishers_info_by_topic(topic)
        )
        if not owners and source == "setpoints":
            return None  # nobody publishes the targets: the parameter is the operator's
        by = ", ".join(owners) if owners else f"the '{source}' source"
        return (
            f"'setpoints' refused: the targets are owned by {by} (target_source '{source}', "
            f"topic '{topic}'); set target_source to 'operator' to set them by hand"
        )

    def target_problems(self, setpoints: Sequence[float], mv_targets=None) -> list[str]:
        """Why CV setpoints (and MV targets, NaN = none) are implausible; [] if they are not.

        Setpoints must lie in their CV's plausible measurement range, MV targets within
        the MV limits.
        """
        outputs = [self.model.outputs[self.model.index("outputs", n)] for n in self.cv_names]
        problems = implausible(setpoints, outputs, MEASUREMENT_MARGIN)
        if mv_targets is not None:
            given = [(v, iv) for v, iv in zip(mv_targets, self.model.inputs) if not np.isnan(v)]
            problems += implausible([g[0] for g in given], [g[1] for g in given], READBACK_MARGIN)
        return problems

    def _all_names(self) -> tuple[str, ...]:
        return self.cv_names + tuple(n for n in self.model.input_names if n not in self.cv_names)

    def _split_targets(self, named: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
        sp = np.array([named.get(n, v) for n, v in zip(self.cv_names, self.setpoints)], float)
        mvt = np.array([named.get(n, np.nan) for n in self.model.input_names], float)
        return sp, mvt
