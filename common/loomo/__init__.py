"""The Loomo socket protocol, used by the gateway (PC side) and the simulated Loomo (robot side).

`frames`: the six ports and their payloads byte for byte (original-system.md §d), codec and framing;
`link`: the TCP client and server that carry them.  Both are re-exported here: `from common import loomo as lp`.
"""
from common.loomo.frames import (BOXES, CMD, DECODERS, N_SLOTS, PORT_BOXES, PORT_CMD, PORT_IMAGE, PORT_POS_MAP,
                                 PORT_POS_PRED, PORT_STATE, PORTS, POSITIONS, STATE, Box, FrameReader,
                                 FrameValidator, OdomState, PortSpec, ProtocolError, StatePlausibility, decode_boxes, decode_cmd,
                                 decode_image, decode_positions, decode_state, encode_boxes, encode_cmd,
                                 encode_image, encode_positions, encode_state, focal_length_px, image_size,
                                 principal_column_px)
from common.loomo.link import ProtocolClient, ProtocolServer

__all__ = ["BOXES", "CMD", "DECODERS", "N_SLOTS", "PORT_BOXES", "PORT_CMD", "PORT_IMAGE", "PORT_POS_MAP",
           "PORT_POS_PRED", "PORT_STATE", "PORTS", "POSITIONS", "STATE", "Box", "FrameReader", "FrameValidator",
           "OdomState", "PortSpec", "ProtocolError", "decode_boxes", "decode_cmd", "decode_image",
           "decode_positions", "decode_state", "encode_boxes", "encode_cmd", "encode_image", "encode_positions",
           "encode_state", "focal_length_px", "image_size", "principal_column_px", "ProtocolClient", "ProtocolServer", "StatePlausibility"]
