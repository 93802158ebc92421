# A whole trained model, from the learner to the policy node (or, chunked, to the firmware).
uint8 FORMAT_CHECKPOINT=1       # navhd checkpoint file bytes (torch, see navhd.checkpoint)
uint8 FORMAT_FIXED_POINT=2      # firmware blob written by `navhd export`

std_msgs/Header header
uint32 model_version            # strictly increasing per learner run
uint8 format                    # one of FORMAT_*
uint8[] data                    # the model bytes
uint32 crc32                    # CRC-32 (IEEE 802.3, as zlib.crc32) of data
string key_id                   # signer's key id (navhd.security.signing.key_id); '' = unsigned
uint8[<=64] signature           # Ed25519 over signing.signed_message(key_id, model_version, format, data)
