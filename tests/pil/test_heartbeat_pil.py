"""Issue 19, item 6: HEARTBEAT's rounding to whole ticks on the real binary. In the AVR's 16-bit int,
ms + 9 wrapped for 65527..65535 ms: acknowledged, but the heartbeat was off (STATUS showed 0)."""

from __future__ import annotations

import pil
import pytest

proto = pil.proto
pytestmark = pytest.mark.slow


@pytest.mark.parametrize("ms, shown", [(500, 500), (65520, 65520), (65527, 65530), (65531, 65535), (65535, 65535)])
def test_heartbeat_timeout_up_to_65535_ms_is_kept(board, ms, shown):
    board.set_gray(pil.gray_from_code(153))
    board.run_ms(30)
    assert isinstance(board.request(proto.Heartbeat(ms)), proto.Ack)
    assert board.request(proto.GetStatus()).heartbeat_timeout_ms == shown
