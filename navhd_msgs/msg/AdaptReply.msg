# bridge_node's answer to one AdaptRequest (adapt_reply), or news of the firmware's own
# (sequence 0: an automatic rollback, the start-up `adapt` parameter).
std_msgs/Header header
uint32 sequence                 # the request answered; 0 = none
string refused                  # '' = sent and answered; else why not (the refusal's cause)
AdaptCommand state              # the firmware's answer: the mode it runs now and its counters
ModelUpdate model               # READ: the running model as the firmware sent it back
                                # (FORMAT_FIXED_POINT, CRC-checked, unsigned: the robot's report)
