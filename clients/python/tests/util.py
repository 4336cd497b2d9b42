"""Constants shared by the server tests (imported as ``util``: pytest puts tests/ on
sys.path)."""

#: Deadline of every unary call in the tests, s.
TIMEOUT_S = 30.0
#: Longest wait for a stream's next message in the tests, s.
STREAM_IDLE_S = 30.0
#: Deadline of calls that wait for phases to end in the tests, s.
WAIT_TIMEOUT_S = 300.0
