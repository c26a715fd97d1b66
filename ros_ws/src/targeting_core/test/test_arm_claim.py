"""The arm's claim: one holder, renewals, expiry, releases and refusals (no ROS)."""

import pytest

from targeting_core.arm_claim import MAX_OWNER_CHARS, ArmClaim


def test_one_holder_at_a_time_and_only_it_may_move_or_release():
    claim = ArmClaim(lease_s=3.0)
    assert claim.refusal("", 0.0) == "" and claim.refusal("/anyone", 0.0) == ""  # nobody holds it
    first = claim.claim("/targeting", 0.0)
    assert first.granted and first.holder == "/targeting" and "3 s" in first.message
    assert claim.refusal("/targeting", 1.0) == ""
    refused = "busy: the arm is claimed by /targeting; goal refused"
    assert claim.refusal("", 1.0) == claim.refusal("/plan", 1.0) == refused
    other = claim.claim("/calibration", 1.0)
    assert not other.granted and other.holder == "/targeting" and "/targeting" in other.message
    refused = claim.release("/calibration", 1.0)
    assert not refused.granted and claim.holder(1.0) == "/targeting"
    released = claim.release("/targeting", 1.5)
    assert released.granted and released.holder == "" and claim.refusal("/plan", 1.5) == ""
    assert claim.release("/targeting", 1.6).granted  # nothing held: nothing to refuse
    assert claim.claim("/calibration", 1.7).granted


def test_a_claim_lasts_its_lease_from_the_last_renewal():
    claim = ArmClaim(lease_s=2.0)
    assert claim.claim("/targeting", 0.0).granted
    assert claim.claim("/targeting", 1.5).message == "renewed"
    assert claim.refusal("/plan", 3.4) != ""  # 1.9 s after the renewal
    assert claim.expired_holder(3.4) == ""
    assert claim.expired_holder(3.5) == "/targeting"  # the holder vanished: its claim lapsed
    assert claim.expired_holder(3.6) == "" and claim.holder(3.6) == ""
    assert claim.refusal("/plan", 3.6) == "" and claim.claim("/plan", 3.6).granted


@pytest.mark.parametrize("owner, reason", [("", "empty"), ("   ", "empty"), ("/a\nb", "control"),
                                           ("x" * (MAX_OWNER_CHARS + 1), "at most")])
def test_a_claim_needs_a_printable_name(owner, reason):
    answer = ArmClaim(lease_s=1.0).claim(owner, 0.0)
    assert not answer.granted and answer.message.startswith("invalid claim") and reason in answer.message


def test_the_lease_must_be_positive():
    with pytest.raises(ValueError, match="lease_s"):
        ArmClaim(lease_s=0.0)
