# First frame either side of a serial link sends: who it is and what it speaks.
uint16 PROTOCOL_VERSION=2       # bump on any change to the wire format (2: Telemetry grew)

uint16 protocol_version         # PROTOCOL_VERSION of the sender
uint32 firmware_version         # sender's build, major << 16 | minor << 8 | patch
uint32 model_version            # model now running (0 = none)
uint8 num_sensors               # ranges per RangeArray the sender expects
uint8 num_actions               # Action.NUM_ACTIONS the sender uses
