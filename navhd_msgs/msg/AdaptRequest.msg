# A request to bridge_node to send the firmware an AdaptCommand (on-board learning on, off,
# rollback, read-back, status), from the ROS graph (adapt_request) or zenoh (cmd/adapt). The
# bridge sends it only when it is signed by one of its trusted_keys and newer than the last one it
# took (docs/BRIDGE.md, navhd.bridge.adapt); refusals are counted by cause. Answered on
# adapt_reply with the same sequence.
uint8 SIGNATURE_FORMAT=128      # the format byte the signature covers (no ModelUpdate.FORMAT_*)
uint16 SEQUENCE_WINDOW_S=300    # a sequence more than this many s from the bridge's clock is refused

uint32 sequence                 # strictly increasing; Unix time in s (or a later number) when made
AdaptCommand command            # command, rate, max_step, close_mm, rollback_below; the answer
                                # fields are not signed and not sent
string<=64 key_id               # signer's key id (navhd.security.signing.key_id); '' = unsigned
uint8[<=64] signature           # Ed25519 over signing.signed_message(key_id, sequence,
                                # SIGNATURE_FORMAT, navhd.bridge.adapt.signed_bytes(robot, command))
