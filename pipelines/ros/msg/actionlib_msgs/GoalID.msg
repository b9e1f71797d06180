# actionlib_msgs/GoalID (Debian packages its C++ header, not its definition): the canonical text,
# MD5 302881f31927c1df708a2dbab0e80ee8 as Debian's actionlib_msgs/GoalID.h.
time stamp
string id
