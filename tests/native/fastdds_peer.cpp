// A ROS 2 swarm simulator built on eProsima Fast DDS (the DDS under ROS 2's default middleware), for
// tests/test_ros2.py: it proves RosSwarm against a DDS implementation and a CDR serializer (Fast CDR) that we
// did not write. It plays n planar robots in lockstep, as `hsi-cosim ros-swarm` does: it subscribes to
// rt/robot_<i>/force (geometry_msgs::msg::dds_::Wrench_) and rt/clock (rosgraph_msgs::msg::dds_::Clock_),
// publishes rt/robot_<i>/odom (nav_msgs::msg::dds_::Odometry_), all reliable, keep last 10, volatile. A clock
// not later than its time resets the robots to their start; a later one advances them under the step's
// forces by the semi-implicit Euler step dq += h (u - c dq) / m, q += h dq (another integrator than ours, on
// purpose). It prints every command it decoded and every state it sent, %.17g:
//   command <clock ns> <robot> <fx> <fy>
//   state <stamp ns> <robot> <x> <y> <vx> <vy>
// Usage: fastdds_peer DOMAIN N M C X1 Y1 ... XN YN   (ends after 10 s without a clock)
// Build: g++ -std=c++17 fastdds_peer.cpp -lfastrtps -lfastcdr
#include <fastcdr/Cdr.h>

#include <string>

using eprosima::fastcdr::Cdr;

struct Wrench { double force[3]; double torque[3]; };
struct Clock { int32_t sec; uint32_t nanosec; };
struct Odometry {
    int32_t sec = 0; uint32_t nanosec = 0; std::string frame_id, child_frame_id;
    double pose[7] = {0}; double pose_covariance[36] = {0}; double twist[6] = {0}; double twist_covariance[36] = {0};
};

void write(Cdr& c, const Wrench& w) { for (double x : w.force) c << x; for (double x : w.torque) c << x; }
void read(Cdr& c, Wrench& w) { for (double& x : w.force) c >> x; for (double& x : w.torque) c >> x; }
void write(Cdr& c, const Clock& k) { c << k.sec << k.nanosec; }
void read(Cdr& c, Clock& k) { c >> k.sec >> k.nanosec; }
void write(Cdr& c, const Odometry& o) {
    c << o.sec << o.nanosec << o.frame_id << o.child_frame_id;
    for (double x : o.pose) c << x;
    for (double x : o.pose_covariance) c << x;
    for (double x : o.twist) c << x;
    for (double x : o.twist_covariance) c << x;
}
void read(Cdr& c, Odometry& o) {
    c >> o.sec >> o.nanosec >> o.frame_id >> o.child_frame_id;
    for (double& x : o.pose) c >> x;
    for (double& x : o.pose_covariance) c >> x;
    for (double& x : o.twist) c >> x;
    for (double& x : o.twist_covariance) c >> x;
}

#include "fastdds_common.hpp"

int main(int argc, char** argv) {
    if (argc < 5) { std::fprintf(stderr, "usage: fastdds_peer DOMAIN N M C X1 Y1 ...\n"); return 2; }
    const int domain = std::atoi(argv[1]), n = std::atoi(argv[2]);
    const double m = std::atof(argv[3]), c = std::atof(argv[4]);
    if (argc != 5 + 2 * n) { std::fprintf(stderr, "fastdds_peer: give 2 N start coordinates\n"); return 2; }
    std::vector<double> q0(2 * n), q(2 * n), dq(2 * n, 0.0), u(2 * n, 0.0);
    for (int k = 0; k < 2 * n; ++k) q0[k] = q[k] = std::atof(argv[5 + k]);

    DomainParticipant* dp = loopback_participant(domain, "fastdds_peer");
    if (!dp) { std::fprintf(stderr, "fastdds_peer: no participant\n"); return 1; }

    TypeSupport wrench(new PubSubType<Wrench>("geometry_msgs::msg::dds_::Wrench_", 48));
    TypeSupport clock(new PubSubType<Clock>("rosgraph_msgs::msg::dds_::Clock_", 8));
    TypeSupport odometry(new PubSubType<Odometry>("nav_msgs::msg::dds_::Odometry_", 1024));
    wrench.register_type(dp);
    clock.register_type(dp);
    odometry.register_type(dp);
    Publisher* pub = dp->create_publisher(PUBLISHER_QOS_DEFAULT);
    Subscriber* sub = dp->create_subscriber(SUBSCRIBER_QOS_DEFAULT);
    DataReaderQos rqos = ros_default(DATAREADER_QOS_DEFAULT);
    DataWriterQos wqos = ros_default(DATAWRITER_QOS_DEFAULT);

    std::vector<DataReader*> commands;
    std::vector<DataWriter*> states;
    for (int i = 1; i <= n; ++i) {
        std::string ns = "rt/robot_" + std::to_string(i);
        commands.push_back(sub->create_datareader(dp->create_topic(ns + "/force", wrench.get_type_name(),
                                                                   TOPIC_QOS_DEFAULT), rqos));
        states.push_back(pub->create_datawriter(dp->create_topic(ns + "/odom", odometry.get_type_name(),
                                                                 TOPIC_QOS_DEFAULT), wqos));
    }
    DataReader* clocks = sub->create_datareader(dp->create_topic("rt/clock", clock.get_type_name(),
                                                                 TOPIC_QOS_DEFAULT), rqos);
    std::printf("ready\n");
    std::fflush(stdout);

    int64_t t_ns = 0;
    bool started = false;
    std::vector<int> fresh(n, 0);
    auto last_clock = std::chrono::steady_clock::now();
    SampleInfo info;
    while (std::chrono::steady_clock::now() - last_clock < std::chrono::seconds(10)) {
        Clock k;
        if (clocks->take_next_sample(&k, &info) != ReturnCode_t::RETCODE_OK || !info.valid_data) {
            std::this_thread::sleep_for(std::chrono::microseconds(100));
            continue;
        }
        last_clock = std::chrono::steady_clock::now();
        int64_t now = ns_of(k.sec, k.nanosec);
        if (!started || now <= t_ns) {  // a run's start: the initial state
            q = q0;
            std::fill(dq.begin(), dq.end(), 0.0);
            std::fill(u.begin(), u.end(), 0.0);
            Wrench drop;
            for (auto* r : commands) while (r->take_next_sample(&drop, &info) == ReturnCode_t::RETCODE_OK) {}
            started = true;
        } else {
            // the step's command of every robot (one per robot per clock), at most 1 s
            auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(1);
            std::fill(fresh.begin(), fresh.end(), 0);
            int got = 0;
            while (got < n && std::chrono::steady_clock::now() < deadline) {
                for (int i = 0; i < n; ++i) {
                    Wrench w;
                    while (commands[i]->take_next_sample(&w, &info) == ReturnCode_t::RETCODE_OK) {
                        if (!info.valid_data) continue;
                        u[2 * i] = w.force[0];
                        u[2 * i + 1] = w.force[1];
                        std::printf("command %lld %d %.17g %.17g\n", (long long)now, i + 1, w.force[0], w.force[1]);
                        if (!fresh[i]) { fresh[i] = 1; ++got; }
                    }
                }
                if (got < n) std::this_thread::sleep_for(std::chrono::microseconds(50));
            }
            double h = double(now - t_ns) / 1e9;
            for (int k2 = 0; k2 < 2 * n; ++k2) {
                dq[k2] += h * (u[k2] - c * dq[k2]) / m;
                q[k2] += h * dq[k2];
            }
        }
        t_ns = now;
        for (int i = 0; i < n; ++i) {
            Odometry o;
            o.sec = int32_t(t_ns / 1000000000);
            o.nanosec = uint32_t(t_ns % 1000000000);
            o.frame_id = "odom";
            o.child_frame_id = "robot_" + std::to_string(i + 1);
            o.pose[0] = q[2 * i];
            o.pose[1] = q[2 * i + 1];
            o.pose[6] = 1.0;  // orientation w
            o.twist[0] = dq[2 * i];
            o.twist[1] = dq[2 * i + 1];
            states[i]->write(&o);
            std::printf("state %lld %d %.17g %.17g %.17g %.17g\n", (long long)t_ns, i + 1, q[2 * i], q[2 * i + 1],
                        dq[2 * i], dq[2 * i + 1]);
        }
        std::fflush(stdout);
    }
    dp->delete_contained_entities();
    DomainParticipantFactory::get_instance()->delete_participant(dp);
    return 0;
}
