# Application-level signature of the message that carries it (issue 14): the Jazzy wheels'
# Fast DDS has no security plugins, so what crosses from off board (the dispatcher's route, a
# ground station's command) is signed by its sender and verified on board.
#
# hmac = HMAC-SHA256(key, "RISOUAV-AUTH-1" | key_id | counter | stamp | message type | every
# other field of the message, canonically encoded): risouav_planner.auth.mac_input and
# message_payload build it (not the CDR bytes, whose padding is not deterministic).
# An empty hmac means the message is unsigned.

# Fingerprint of the key (risouav_planner.auth.key_fingerprint): which key signed, hence
# whose counter this is.
string key_id

# Strictly increasing per key (the signer starts at its wall clock in ns): a receiver accepts
# only a counter above the last it accepted for this key_id, so a recorded message replays
# nowhere.
uint64 counter

# Wall-clock (UTC) time of signing; receivers refuse a stamp outside their window (30 s).
builtin_interfaces/Time stamp

# The 32-byte HMAC-SHA256 tag; empty = unsigned.
uint8[] hmac
