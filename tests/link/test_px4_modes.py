import pytest

from stt_offboard.link import px4_modes as m


@pytest.mark.parametrize(
    ("mode", "word"),
    [
        (m.OFFBOARD, 0x00060000),
        (m.POSCTL, 0x00030000),
        (m.AUTO_LOITER, 0x03040000),
        (m.AUTO_LAND, 0x06040000),
        (m.AUTO_TAKEOFF, 0x02040000),
        (m.AUTO_RTL, 0x05040000),
    ],
)
def test_custom_mode_word_matches_px4(mode: m.Px4Mode, word: int) -> None:
    assert mode.custom_mode == word
    assert m.Px4Mode.from_custom_mode(word) == mode


def test_set_mode_params_are_unpacked_bytes() -> None:
    assert m.AUTO_LAND.set_mode_params() == (1.0, 4.0, 6.0)
    assert m.OFFBOARD.set_mode_params() == (1.0, 6.0, 0.0)


def test_names() -> None:
    assert str(m.AUTO_LOITER) == "AUTO.LOITER"
    assert str(m.OFFBOARD) == "OFFBOARD"
    assert "UNKNOWN" in m.Px4Mode(99).name
