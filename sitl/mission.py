"""MAVLink mission protocol, as far as a geofence needs it (mission_type FENCE).

Upload: MISSION_COUNT -> the vehicle requests each item with MISSION_REQUEST_INT
(re-requesting after a timeout, as the protocol makes the receiver responsible)
-> MISSION_ACK. Download: MISSION_REQUEST_LIST -> MISSION_COUNT, then one
MISSION_ITEM_INT per MISSION_REQUEST_INT. Clear: MISSION_CLEAR_ALL -> MISSION_ACK.
Plain missions and rally points are not simulated: their lists read back empty
and uploads are answered MAV_MISSION_UNSUPPORTED.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

from .geofence import FenceItem, VehicleFence, items_problem

MISSION_TYPE_FENCE = mavlink.MAV_MISSION_TYPE_FENCE
REQUEST_TIMEOUT_S = 0.25
Peer = tuple[int, int]  # (system id, component id) of the ground station in the transfer
MAX_REREQUESTS = 20


class MissionServer:
    def __init__(
        self,
        fence: VehicleFence,
        send: Callable[[mavlink.MAVLink_message], None],
        mav: mavlink.MAVLink,
        on_fence_changed: Callable[[], None] | None = None,
    ) -> None:
        self.fence = fence
        self.send = send
        self.mav = mav
        self.on_fence_changed = on_fence_changed or (lambda: None)
        # upload in progress
        self._up_count = 0
        self._up_items: list[FenceItem] = []
        self._up_peer: tuple[int, int] = (0, 0)
        self._up_last_req_s = 0.0
        self._up_retries = 0
        self._active = False
        self._handlers: dict[str, Callable[[mavlink.MAVLink_message, Peer, int, float], None]] = {
            "MISSION_COUNT": self._count,
            "MISSION_ITEM_INT": self._item,
            "MISSION_ITEM": self._item,
            "MISSION_REQUEST_LIST": self._request_list,
            "MISSION_REQUEST_INT": self._request_item,
            "MISSION_REQUEST": self._request_item,
            "MISSION_CLEAR_ALL": self._clear,
        }

    def _ack(self, peer: tuple[int, int], result: int, mission_type: int) -> None:
        self.send(self.mav.mission_ack_encode(peer[0], peer[1], result, mission_type))

    def _request(self, now_s: float) -> None:
        self.send(
            self.mav.mission_request_int_encode(
                self._up_peer[0], self._up_peer[1], len(self._up_items), MISSION_TYPE_FENCE
            )
        )
        self._up_last_req_s = now_s

    def handle(self, m: mavlink.MAVLink_message, now_s: float) -> bool:
        """Process a mission-protocol message; False if it is not one."""
        t = m.get_type()
        handler = self._handlers.get(t)
        if handler is None:
            return t in ("MISSION_ACK", "MISSION_SET_CURRENT")  # end of a download / no mission: nothing to do
        handler(m, (m.get_srcSystem(), m.get_srcComponent()), getattr(m, "mission_type", 0), now_s)
        return True

    def _count(self, m: mavlink.MAVLink_message, peer: Peer, mtype: int, now_s: float) -> None:
        """MISSION_COUNT: an upload starts (or an empty one clears the fence)."""
        if mtype != MISSION_TYPE_FENCE:
            self._ack(peer, mavlink.MAV_MISSION_UNSUPPORTED, mtype)
            return
        if m.count == 0:
            self.fence.set_items([])
            self._active = False
            self._ack(peer, mavlink.MAV_MISSION_ACCEPTED, mtype)
            self.on_fence_changed()
            return
        self._up_count, self._up_items, self._up_peer = m.count, [], peer
        self._up_retries, self._active = 0, True
        self._request(now_s)

    def _item(self, m: mavlink.MAVLink_message, peer: Peer, mtype: int, now_s: float) -> None:
        """MISSION_ITEM(_INT) of an upload: request the next one, or check and store the fence."""
        if not self._active or mtype != MISSION_TYPE_FENCE or m.seq != len(self._up_items):
            return  # not uploading, or a duplicate / out of order: the pending request stands
        if m.get_type() == "MISSION_ITEM_INT":
            lat, lon = m.x * 1e-7, m.y * 1e-7
        else:
            lat, lon = float(m.x), float(m.y)
        self._up_items.append(FenceItem(m.command, m.frame, m.param1, m.param2, lat, lon, m.z))
        self._up_retries = 0
        if len(self._up_items) < self._up_count:
            self._request(now_s)
            return
        self._active = False
        if items_problem(self._up_items):
            self._ack(peer, mavlink.MAV_MISSION_INVALID, mtype)
            return
        self.fence.set_items(self._up_items)
        self._ack(peer, mavlink.MAV_MISSION_ACCEPTED, mtype)
        self.on_fence_changed()

    def _request_list(self, m: mavlink.MAVLink_message, peer: Peer, mtype: int, now_s: float) -> None:
        n = len(self.fence.items) if mtype == MISSION_TYPE_FENCE else 0
        self.send(self.mav.mission_count_encode(peer[0], peer[1], n, mtype))

    def _request_item(self, m: mavlink.MAVLink_message, peer: Peer, mtype: int, now_s: float) -> None:
        """MISSION_REQUEST(_INT) of a download: send that item."""
        items = self.fence.items if mtype == MISSION_TYPE_FENCE else []
        if not 0 <= m.seq < len(items):
            self._ack(peer, mavlink.MAV_MISSION_INVALID_SEQUENCE, mtype)
            return
        it = items[m.seq]
        z = it.alt_m if math.isfinite(it.alt_m) else 0.0
        lat, lon = int(round(it.lat_deg * 1e7)), int(round(it.lon_deg * 1e7))
        self.send(
            self.mav.mission_item_int_encode(
                peer[0], peer[1], m.seq, it.frame, it.command, 0, 1, it.param1, it.param2, 0.0, 0.0, lat, lon, z, mtype
            )
        )

    def _clear(self, m: mavlink.MAVLink_message, peer: Peer, mtype: int, now_s: float) -> None:
        if mtype in (MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_ALL):
            self.fence.set_items([])
            self.on_fence_changed()
        self._active = False
        self._ack(peer, mavlink.MAV_MISSION_ACCEPTED, mtype)

    def tick(self, now_s: float) -> None:
        """Re-request a missing upload item; give up (MISSION_ACK error) after too many tries."""
        if not self._active or now_s - self._up_last_req_s < REQUEST_TIMEOUT_S:
            return
        self._up_retries += 1
        if self._up_retries > MAX_REREQUESTS:
            self._active = False
            self._ack(self._up_peer, mavlink.MAV_MISSION_OPERATION_CANCELLED, MISSION_TYPE_FENCE)
            return
        self._request(now_s)
