"""Tools on a live bus or a recording: topic tools (topics, echo, hz) and replay."""
