# A ground station's command to the mission (issue 14), on /ground/command: the bridge runs
# it only when auth verifies against its command key (risouav_planner.auth.CommandVerifier).

string START=start
string HOLD=hold
string LAND=land

# One of START, HOLD, LAND.
string command

# Signature of the command (see Authentication.msg); empty = unsigned, refused.
Authentication auth
