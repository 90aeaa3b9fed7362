"""The space file of a lab campaign (TOML, read with the standard library's ``tomllib``).

It names the plant and control parameters with bounds and units, the batch size, the initial
design count, the convergence settings of the outer and inner loops (Eq. 24), the window
schedule (Fig. 3) and, optionally, the economic parameters of Table 4: the settings of a
co-design run (:class:`~codesign_bo.settings.CoDesignSettings`, whose layout, defaults and
checks it uses).  Every key is checked; a mistake raises
:class:`~codesign_bo.errors.InvalidInputError` naming the file and the key.  The file is data
only: nothing in it is executed.

>>> spec = CampaignSpec.from_toml('''
... batch_size = 2
... [plant.a]
... lower = 0.0
... upper = 1.0
... [control.u]
... lower = 0.0
... upper = 1.0
... unit = "V"
... [windows]
... settle_s = 5.0
... perform_s = 5.0
... experiment_s = 100.0
... ''')
>>> spec.batch_size, spec.control_space.names, spec.schedule.n_windows
(2, ('u',), 10)
>>> CampaignSpec.from_toml("batch_size = 0\\n[plant.a]\\nlower = 0\\nupper = 1", where="s.toml")
Traceback (most recent call last):
...
codesign_bo.errors.InvalidInputError: s.toml: batch_size: must be an integer >= 1, got 0
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..bo.optimizer import MAX_BATCH_SIZE, BatchBayesianOptimizer
from ..errors import InvalidInputError
from ..settings import CoDesignSettings, differences, printable, setting
from .simulator import SIMULATOR_KEYS, SimulatorSpec

__all__ = ["CampaignSpec", "check_batch_size", "printable", "read_space_file"]


def check_batch_size(value: Any, field: str = "batch_size") -> int:
    """A batch size (or a count of extra designs): an integer from 1 to the optimizer's limit
    :data:`~codesign_bo.bo.optimizer.MAX_BATCH_SIZE`.

    >>> check_batch_size(100000)
    Traceback (most recent call last):
    ...
    codesign_bo.errors.InvalidInputError: batch_size: 100000 is more than the limit of 256
    """
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise InvalidInputError(field, f"must be an integer >= 1, got {value!r}")
    if value > MAX_BATCH_SIZE:
        raise InvalidInputError(field, f"{value} is more than the limit of {MAX_BATCH_SIZE}")
    return int(value)


def read_space_file(path: str | Path) -> str:
    """The text of a space file, as its author wrote it (kept with the campaign)."""
    p = Path(path)
    try:
        return p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InvalidInputError("space", f"no such file {str(p)!r}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InvalidInputError("space", f"cannot read {str(p)!r}: {exc}") from None


@dataclass(frozen=True)
class CampaignSpec(CoDesignSettings):
    """Everything a campaign is made with; stored with it and compared on every use.

    The settings of :class:`~codesign_bo.settings.CoDesignSettings` (the same fields,
    defaults and checks), read from a space file, which must name the plant and control
    parameters and the windows' ``settle_s`` and ``perform_s``, and fit two windows in the
    experiment (the inner loop's initial settings); and, optionally, the campaign's
    simulator (the ``[simulator]`` table, :class:`~codesign_bo.campaign.simulator.SimulatorSpec`).
    """

    simulator: SimulatorSpec | None = setting(
        None,
        "simulator",
        SimulatorSpec.from_value,
        dump=lambda v, s: None if v is None else v.to_mapping(),
        keys=SIMULATOR_KEYS,
    )

    # ------------------------------------------------------------------ reading
    @classmethod
    def from_file(cls, path: str | Path, batch_size: int | None = None) -> CampaignSpec:
        """Read a space file; ``batch_size`` (``--batch-size``) overrides the file's."""
        return cls.from_toml(read_space_file(path), where=str(Path(path)), batch_size=batch_size)

    @classmethod
    def from_toml(
        cls, text: str, *, where: str = "space file", batch_size: int | None = None
    ) -> CampaignSpec:
        """Parse and check the text of a space file (``where`` names it in errors)."""
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise InvalidInputError(where, f"not valid TOML: {exc}") from None
        except RecursionError:  # arrays or tables nested thousands deep
            raise InvalidInputError(where, "not a space file: nested too deeply") from None
        if batch_size is not None:  # --batch-size: refused under its own name
            data["batch_size"] = check_batch_size(batch_size)
        spec = cls.from_mapping(data, where=where)
        # a results file's or an export's columns would be ambiguous (checked for new files
        # only: a campaign an older version stored that way still opens)
        both = [n for n in spec.control_space.names if n in spec.plant_space.names]
        if both:
            raise InvalidInputError(
                f"{printable(where)}: control.{printable(both[0])}",
                "is also a plant parameter; give them distinct names",
            )
        return spec

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], *, where: str = "space file") -> CampaignSpec:
        """Build from parsed TOML (or a stored campaign's config)."""

        def err(key: str, problem: str) -> InvalidInputError:
            return InvalidInputError(f"{printable(where)}: {key}", problem)

        spec = super().from_mapping(data, where=where)
        for key, sp in (("plant", spec.plant_space), ("control", spec.control_space)):
            if sp is None:
                raise err(key, f"needs at least one parameter, e.g. [{key}.x] lower/upper")
        if "windows" not in data:
            raise err("windows.settle_s", "missing (seconds)")
        n = spec.n_windows
        if n < 2:
            raise err("windows", f"only {n} window(s) fit in the experiment; the tuner needs 2")
        # whatever else the outer optimizer refuses is refused here, before the campaign is
        # stored (a stored campaign its optimizer refuses could never be opened again)
        try:
            BatchBayesianOptimizer(spec.plant_space, **spec.optimizer_settings())
        except InvalidInputError as exc:
            raise err(exc.field, exc.problem) from None
        return spec

    def config(self) -> dict[str, Any]:
        """:meth:`CoDesignSettings.config`, with ``simulator`` only when there is one (a
        campaign without a simulator is identified as before)."""
        out = super().config()
        if out.get("simulator") is None:
            out.pop("simulator", None)
        return out

    def differences(self, other: CoDesignSettings) -> list[str]:
        """The keys (dotted) where two specs differ."""
        return differences(self.to_mapping(), other.to_mapping())
