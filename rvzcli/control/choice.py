"""Controllers by name, without importing them (the CLI's --help and the library stay light)."""

from __future__ import annotations

from enum import StrEnum


class ControllerChoice(StrEnum):
    """The paper's two controllers. Every plug-in is selected by its name (rvzcli.control.registry);
    these two are the ones `rvz compare`, sweeps and the trade-off run."""

    JOINT = "joint"
    CONSENSUS = "consensus"


EXTERNAL = "external"  # no controller in the process: the vehicles obey setpoints from beyond it (rvz serve)
