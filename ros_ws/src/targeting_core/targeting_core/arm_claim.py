"""Who owns the arm: one claim at a time, held by a named owner for a lease it renews (ROS-free).

A client that runs a sequence of motions (the /targeting node during a goal) claims the arm so
that no other client moves it between its motions; MoveToPose goals of any other owner are
refused while the claim holds. The claim lasts ``lease_s`` from its last request, so a claimant
that dies or hangs loses it without anyone's help. Not thread-safe: the node holds its lock.
"""

from __future__ import annotations

import dataclasses

MAX_OWNER_CHARS = 256
"""Longest owner name accepted (a ROS node's fully qualified name is far shorter)."""


@dataclasses.dataclass(frozen=True)
class ClaimAnswer:
    """The answer to a claim or release request."""

    granted: bool
    holder: str
    message: str


def owner_problem(owner: str) -> str:
    """Why ``owner`` cannot hold a claim ('' when it can)."""
    if not owner.strip():
        return "owner is empty: claim with the node's name"
    if len(owner) > MAX_OWNER_CHARS:
        return f"owner has {len(owner)} characters, at most {MAX_OWNER_CHARS}"
    if not owner.isprintable():
        return "owner holds control characters"
    return ""


class ArmClaim:
    """The claim on the arm; every method takes ``now``, a monotonic time [s]."""

    def __init__(self, lease_s: float) -> None:
        if not lease_s > 0.0:
            raise ValueError(f"lease_s must be > 0, got {lease_s}")
        self.lease_s = float(lease_s)
        self._holder = ""
        self._expires = 0.0

    def holder(self, now: float) -> str:
        """Who holds the arm now ('' = nobody); an expired claim is dropped here."""
        if self._holder and now >= self._expires:
            self._holder = ""
        return self._holder

    def expired_holder(self, now: float) -> str:
        """The owner whose lease ran out by ``now`` without a renewal ('' if none): drops its claim."""
        lapsed = self._holder if self._holder and now >= self._expires else ""
        self.holder(now)
        return lapsed

    def claim(self, owner: str, now: float) -> ClaimAnswer:
        """Take or renew the claim for ``owner``; refused while another owner holds it."""
        if problem := owner_problem(owner):
            return ClaimAnswer(False, self.holder(now), f"invalid claim: {problem}")
        holder = self.holder(now)
        if holder and holder != owner:
            return ClaimAnswer(False, holder, f"the arm is claimed by {holder}")
        self._holder, self._expires = owner, now + self.lease_s
        return ClaimAnswer(True, owner, "renewed" if holder else f"claimed by {owner} for {self.lease_s:g} s")

    def release(self, owner: str, now: float) -> ClaimAnswer:
        """Give the claim of ``owner`` up; refused when another owner holds it."""
        holder = self.holder(now)
        if not holder:
            return ClaimAnswer(True, "", "no claim held")
        if holder != owner:
            return ClaimAnswer(False, holder, f"the arm is claimed by {holder}, not {owner!r}")
        self._holder = ""
        return ClaimAnswer(True, "", f"released by {owner}")

    def refusal(self, owner: str, now: float) -> str:
        """Why a motion of ``owner`` must be refused now ('' when it may run): another holds the claim."""
        holder = self.holder(now)
        if holder and holder != owner:
            return f"busy: the arm is claimed by {holder}; goal refused"
        return ""
