# On-board learning of C (the action hypervectors), set over the serial link by the host
# (bridge_node); the firmware answers each one with its own AdaptCommand: the mode it now runs
# and its counters. At boot learning is off. B and b never change.
uint8 OFF=0                     # learning off; the C it has (adapted or not) keeps running
uint8 IMITATION=1               # mode bit: host Actions (reason COMMANDED) are labels for C
uint8 REINFORCE=2               # mode bit: the on-board reward updates C
uint8 ROLLBACK=8                # the C the firmware started learning from back; learning off
uint8 READ=9                    # send the running model back as ModelChunks (robot -> host)
uint8 STATUS=10                 # change nothing, only answer
uint8 MAX_STEP=8                # largest max_step

uint8 command                   # OFF, IMITATION | REINFORCE (1..3), ROLLBACK, READ or STATUS
uint8 rate                      # step gain 0..255 (navhd.export.adapt)
uint8 max_step                  # 1..MAX_STEP int8 units per dimension per update
uint16 close_mm                 # a valid range under this is "too close" (reward -100)
int16 rollback_below            # running reward (Q8: 256 = +1) under this rolls back
uint32 updates                  # answer: updates applied since learning started
uint32 refused                  # answer: updates refused (a score could overflow)
uint32 frames                   # answer: frames rewarded since learning started
int32 reward_avg                # answer: running reward, Q8
uint8 rolled_back               # answer: 1 when the running reward rolled C back
