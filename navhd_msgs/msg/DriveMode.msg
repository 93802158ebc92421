# Who drives the motors, set over the serial link by the host (bridge_node); the firmware answers
# each one with its own DriveMode, the mode it now runs. At boot the firmware is ONBOARD.
uint8 ONBOARD=0                 # the firmware's own model decides on each sensor frame
uint8 HOST=1                    # host Actions decide, each only until HOST_TIMEOUT_MS after it
uint16 HOST_TIMEOUT_MS=500      # no host Action for this long: the firmware stops the motors

uint8 mode                      # ONBOARD or HOST
