// A Phantom Omni ROS 2 driver stand-in built on eProsima Fast DDS, for tests/test_ros_device.py: it proves
// RosDevice against a DDS implementation and a CDR serializer (Fast CDR) that we did not write, with the
// drivers' own message layout (omni_common's omni_state, ROS 2 port). At RATE Hz it publishes
// rt/phantom/joint_states (sensor_msgs::msg::dds_::JointState_: the stamp of the system clock, six names,
// six positions, no velocities or efforts) of a scripted motion of OpenHaptics' joints (turret, thigh, shin)
// mapped as that driver maps them (waist = -turret, shoulder = thigh, elbow = shin - thigh, the gimbal's
// yaw, pitch, roll at their offsets pi, -3 pi / 4, -pi), and takes rt/phantom/force_feedback
// (omni_msgs::msg::dds_::OmniFeedback_: force, position). It prints, %.17g:
//   state <stamp ns> <waist> <shoulder> <elbow>
//   force <fx> <fy> <fz> <px> <py> <pz>
// Usage: fastdds_driver DOMAIN RATE SECONDS
// Build: g++ -std=c++17 fastdds_driver.cpp -lfastrtps -lfastcdr
#include <fastcdr/Cdr.h>

#include <cmath>
#include <string>
#include <vector>

using eprosima::fastcdr::Cdr;

struct JointState {
    int32_t sec = 0; uint32_t nanosec = 0; std::string frame_id;
    std::vector<std::string> name; std::vector<double> position, velocity, effort;
};
struct OmniFeedback { double force[3]; double position[3]; };

void write(Cdr& c, const JointState& j) {
    c << j.sec << j.nanosec << j.frame_id << j.name << j.position << j.velocity << j.effort;
}
void read(Cdr& c, JointState& j) {
    c >> j.sec >> j.nanosec >> j.frame_id >> j.name >> j.position >> j.velocity >> j.effort;
}
void write(Cdr& c, const OmniFeedback& f) { for (double x : f.force) c << x; for (double x : f.position) c << x; }
void read(Cdr& c, OmniFeedback& f) { for (double& x : f.force) c >> x; for (double& x : f.position) c >> x; }

#include "fastdds_common.hpp"

int main(int argc, char** argv) {
    if (argc != 4) { std::fprintf(stderr, "usage: fastdds_driver DOMAIN RATE SECONDS\n"); return 2; }
    const int domain = std::atoi(argv[1]);
    const double rate = std::atof(argv[2]), seconds = std::atof(argv[3]);
    DomainParticipant* dp = loopback_participant(domain, "fastdds_driver");
    if (!dp) { std::fprintf(stderr, "fastdds_driver: no participant\n"); return 1; }
    TypeSupport joints(new PubSubType<JointState>("sensor_msgs::msg::dds_::JointState_", 1024));
    TypeSupport feedback(new PubSubType<OmniFeedback>("omni_msgs::msg::dds_::OmniFeedback_", 48));
    joints.register_type(dp);
    feedback.register_type(dp);
    DataWriter* states = dp->create_publisher(PUBLISHER_QOS_DEFAULT)->create_datawriter(
        dp->create_topic("rt/phantom/joint_states", joints.get_type_name(), TOPIC_QOS_DEFAULT),
        ros_default(DATAWRITER_QOS_DEFAULT));
    DataReader* forces = dp->create_subscriber(SUBSCRIBER_QOS_DEFAULT)->create_datareader(
        dp->create_topic("rt/phantom/force_feedback", feedback.get_type_name(), TOPIC_QOS_DEFAULT),
        ros_default(DATAREADER_QOS_DEFAULT));
    std::printf("ready\n");
    std::fflush(stdout);

    JointState j;
    j.name = {"waist", "shoulder", "elbow", "yaw", "pitch", "roll"};
    j.position.resize(6);
    const auto start = std::chrono::steady_clock::now();
    const auto period = std::chrono::duration<double>(1.0 / rate);
    SampleInfo info;
    for (long k = 0; std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count() < seconds; ++k) {
        // At the time it is stamped (as a device is read), and bounded: a state is never out of range however
        // long discovery takes, and a burst after a stall keeps the speeds that the stamps give
        const double t = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
        const double s = std::sin(2.0 * M_PI * 0.5 * t);
        const double turret = 0.2 * s, thigh = 0.1 + 0.1 * s, shin = 0.2 - 0.05 * s;
        j.position = {-turret, thigh, shin - thigh, M_PI, -3.0 * M_PI / 4.0, -M_PI};
        const int64_t now = std::chrono::duration_cast<std::chrono::nanoseconds>(
            std::chrono::system_clock::now().time_since_epoch()).count();
        j.sec = int32_t(now / 1000000000);
        j.nanosec = uint32_t(now % 1000000000);
        // Logged before it is written: a state the device holds is then in the log even if we are killed.
        std::printf("state %lld %.17g %.17g %.17g\n", (long long)ns_of(j.sec, j.nanosec), j.position[0],
                    j.position[1], j.position[2]);
        std::fflush(stdout);
        states->write(&j);
        OmniFeedback f;
        while (forces->take_next_sample(&f, &info) == ReturnCode_t::RETCODE_OK) {
            if (info.valid_data)
                std::printf("force %.17g %.17g %.17g %.17g %.17g %.17g\n", f.force[0], f.force[1], f.force[2],
                            f.position[0], f.position[1], f.position[2]);
        }
        std::fflush(stdout);
        std::this_thread::sleep_until(start + (k + 1) * period);
    }
    dp->delete_contained_entities();
    DomainParticipantFactory::get_instance()->delete_participant(dp);
    return 0;
}
