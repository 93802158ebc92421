# Health of the robot's control loop, from the firmware (or the policy node) about once a second.
uint8 STOP_REASON_NONE=0        # stop_reason before the first fail-safe STOP since boot

std_msgs/Header header
uint32 uptime_ms                # ms since boot
float32 loop_period             # s, mean period of the sense-infer-act loop since the last report
uint32 inference_instructions   # instructions of the last inference (0 when not counted)
uint32 inference_cycles         # CPU cycles of the last inference (0 when not counted)
uint32 frames_received          # valid frames decoded since boot
uint32 frames_dropped           # frames lost or refused since boot (all causes)
uint32 crc_errors               # frames refused for a bad CRC since boot
uint32 watchdog_trips           # times the motors were stopped by the 500 ms watchdog
uint32 model_version            # version of the model now running
uint32 host_action_timeouts     # of watchdog_trips, those in host drive mode: no host Action
                                # within DriveMode.HOST_TIMEOUT_MS, since boot
uint32 malformed_actions        # host Actions that stopped the motors at once, since boot: no
                                # such action, or source FIRMWARE (host drive mode only)
uint8 stop_reason               # why the firmware last stopped the motors by itself (fail-safe
                                # STOP), an Action.REASON_*: STALE (the watchdog), MALFORMED,
                                # UNKNOWN (too many NaN ranges); STOP_REASON_NONE (0) when none
                                # since boot. Kept when driving resumes: the counters say how often
