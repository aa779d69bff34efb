"""The issue-14 scenario keys that span sections: the tracked channel needs a signal preset, a
named receiver clock needs a [filter] whose clock densities it sets (the kinematic filter's
process_noise, and with the dynamic filter its shared clock and uplink clock; docs/standards.md).

Kept apart from `lunanav.scenario.standards` so that `lunanav validate` imports no scipy.
"""

from __future__ import annotations

from lunanav.core.errors import ScenarioError
from lunanav.scenario.schema import Scenario


def check_standards_keys(file: str, m: Scenario) -> None:
    """The issue-14 keys that span sections (the rest is in the schema)."""
    r = m.receiver
    if r.channel is not None and m.payload.signal is None:
        raise ScenarioError(file, "receiver.channel", "needs a signal preset",
                            '[payload] signal = "lsis-afs" or "lcns-bpsk10"')
    if r.clock is not None:
        if m.filter is None:
            raise ScenarioError(file, "receiver.clock", "sets the filter's clock process "
                                "noise: the scenario has no [filter]", "a [filter] section")
        pn = m.filter.process_noise  # by value: trade studies pass whole dumped sections
        clash = [k for k in ("clock_m", "drift_mps")
                 if getattr(pn, k) != type(pn).model_fields[k].default]
        if clash:
            raise ScenarioError(file, f"filter.process_noise.{clash[0]}",
                                f"set by [receiver] clock = {r.clock!r}", "leave it out")
        _check_dynamic_clock_keys(file, m)
        if m.filter.process_noise_model != "continuous":
            raise ScenarioError(file, "receiver.clock", "a named clock gives continuous "
                                "densities", 'filter.process_noise_model = "continuous"')


def _check_dynamic_clock_keys(file: str, m: Scenario) -> None:
    """A named clock also sets the dynamic filter's receiver clocks: the shared clock's and
    the uplink's random walks must keep their defaults (by value, as above)."""
    if m.filter.model != "dynamic":
        return
    cn = m.filter.shared_clock_noise
    clash = [f"filter.shared_clock_noise.{k}" for k in ("clock_m", "drift_mps")
             if getattr(cn, k) != type(cn).model_fields[k].default]
    up = m.sources.uplink if m.sources is not None else None
    if up is not None:
        clash += [f"sources.uplink.{k}" for k in ("clock_walk_m", "drift_walk_mps")
                  if getattr(up, k) != type(up).model_fields[k].default]
    if clash:
        raise ScenarioError(file, clash[0], f"set by [receiver] clock = {m.receiver.clock!r}",
                            "leave it out")
