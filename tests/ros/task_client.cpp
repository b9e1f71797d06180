// trocar_task_client: a console's side of /trocar/task, in a process of its own. Sends the task
// file ~task as the goal, records the feedback, optionally cancels the task ~abort_after seconds
// after the feedback first reports state ~abort_in, waits for the result (at most ~timeout s) and
// writes a JSON summary to ~out: the result's final state, reason and completed flag, the goal's
// terminal status (SUCCEEDED, ABORTED, PREEMPTED, ...), the feedback messages received, the states
// they named, and the wall time of the cancel (s, 0 if none).
#include <actionlib/client/simple_action_client.h>
#include <ros/ros.h>

#include <fstream>
#include <iostream>
#include <set>
#include <sstream>
#include <string>

#include "trocar_msgs/TaskAction.h"

int main(int argc, char** argv) {
  ros::init(argc, argv, "trocar_task_client", ros::init_options::AnonymousName);
  ros::NodeHandle pn("~");
  std::string task, out = "task_client.json", abort_in;
  double abort_after = 0.0, timeout = 200.0;
  pn.param<std::string>("task", task, task);
  pn.param<std::string>("out", out, out);
  pn.param<std::string>("abort_in", abort_in, abort_in);
  pn.param("abort_after", abort_after, abort_after);
  pn.param("timeout", timeout, timeout);
  std::ifstream in(task);
  if (!in) {
    std::cerr << "trocar_task_client: " << task << ": cannot open\n";
    return 2;
  }
  std::stringstream text;
  text << in.rdbuf();
  actionlib::SimpleActionClient<trocar_msgs::TaskAction> client("/trocar/task", true);
  if (!client.waitForServer(ros::Duration(60.0))) {
    std::cerr << "trocar_task_client: no /trocar/task server within 60 s\n";
    return 1;
  }
  long feedback = 0;
  std::set<std::string> states;
  double seen_at = -1.0, cancel_s = 0.0;
  bool cancelled = false;
  trocar_msgs::TaskGoal goal;
  goal.task_yaml = text.str();
  client.sendGoal(goal, actionlib::SimpleActionClient<trocar_msgs::TaskAction>::SimpleDoneCallback(),
                  actionlib::SimpleActionClient<trocar_msgs::TaskAction>::SimpleActiveCallback(),
                  [&](const trocar_msgs::TaskFeedbackConstPtr& f) {
                    ++feedback;
                    states.insert(f->state);
                    if (!abort_in.empty() && f->state == abort_in && seen_at < 0.0) seen_at = ros::WallTime::now().toSec();
                  });
  const double t0 = ros::WallTime::now().toSec();
  while (ros::ok() && !client.getState().isDone() && ros::WallTime::now().toSec() - t0 < timeout) {
    if (!cancelled && seen_at >= 0.0 && ros::WallTime::now().toSec() - seen_at >= abort_after) {
      client.cancelGoal();
      cancel_s = ros::WallTime::now().toSec();
      cancelled = true;
    }
    ros::spinOnce();
    ros::WallDuration(0.005).sleep();
  }
  const actionlib::SimpleClientGoalState st = client.getState();
  const trocar_msgs::TaskResultConstPtr r = client.getResult();
  std::ofstream f(out);
  auto quote = [](const std::string& s) {
    std::string o = "\"";
    for (char c : s) o += (c == '"' || c == '\\') ? std::string("\\") + c : std::string(1, c);
    return o + "\"";
  };
  std::string list;
  for (const auto& s : states) list += (list.empty() ? "" : ", ") + quote(s);
  f << "{\"status\": " << quote(st.toString()) << ", \"final_state\": " << quote(r ? r->final_state : "")
    << ", \"reason\": " << quote(r ? r->reason : "") << ", \"completed\": " << (r && r->completed ? "true" : "false")
    << ", \"feedback\": " << feedback << ", \"states\": [" << list << "], \"cancel_s\": " << std::fixed << cancel_s << "}\n";
  return f ? 0 : 1;
}
