# A trial's start or end, with all its labels (the /tacticli/trial channel of a session).
# event: "start" or "end"; header_json: the trial's header (object, labels, movement,
# morphology, session, ...) as canonical JSON, exactly as tacticli stores it.
std_msgs/Header header
string event
string trial_id
string header_json
