// What the Fast DDS peers of the tests share (tests/native/fastdds_peer.cpp, fastdds_driver.cpp): a type as
// Fast DDS's own code generator writes one (Fast CDR, DDS_CDR with its encapsulation), a participant on loopback
// only, and ROS 2's default QoS (reliable, keep last 10, volatile). Each message type T needs
// write(Cdr&, const T&) and read(Cdr&, T&) declared before this header.
#pragma once
#include <fastcdr/Cdr.h>
#include <fastcdr/FastBuffer.h>
#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/topic/TopicDataType.hpp>
#include <fastdds/dds/topic/TypeSupport.hpp>
#include <fastdds/rtps/transport/UDPv4TransportDescriptor.h>
#include <fastrtps/utils/IPLocator.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <memory>
#include <string>
#include <thread>
#include <vector>

using namespace eprosima::fastdds::dds;
using eprosima::fastcdr::Cdr;
using eprosima::fastcdr::FastBuffer;
using eprosima::fastrtps::rtps::SerializedPayload_t;
using eprosima::fastrtps::rtps::InstanceHandle_t;

// A type as Fast DDS's own code generator writes one: Fast CDR, DDS_CDR (XCDR1) with its encapsulation.
template <class T>
class PubSubType : public TopicDataType {
public:
    PubSubType(const char* name, uint32_t size) { setName(name); m_typeSize = size + 4; m_isGetKeyDefined = false; }
    bool serialize(void* data, SerializedPayload_t* payload) override {
        FastBuffer buffer(reinterpret_cast<char*>(payload->data), payload->max_size);
        Cdr ser(buffer, Cdr::DEFAULT_ENDIAN, Cdr::DDS_CDR);
        payload->encapsulation = ser.endianness() == Cdr::BIG_ENDIANNESS ? CDR_BE : CDR_LE;
        ser.serialize_encapsulation();
        write(ser, *static_cast<T*>(data));
        payload->length = static_cast<uint32_t>(ser.getSerializedDataLength());
        return true;
    }
    bool deserialize(SerializedPayload_t* payload, void* data) override {
        FastBuffer buffer(reinterpret_cast<char*>(payload->data), payload->length);
        Cdr deser(buffer, Cdr::DEFAULT_ENDIAN, Cdr::DDS_CDR);
        try {
            deser.read_encapsulation();
            read(deser, *static_cast<T*>(data));
        } catch (...) {
            return false;
        }
        return true;
    }
    std::function<uint32_t()> getSerializedSizeProvider(void*) override { return [this] { return m_typeSize; }; }
    void* createData() override { return new T(); }
    void deleteData(void* data) override { delete static_cast<T*>(data); }
    bool getKey(void*, InstanceHandle_t*, bool) override { return false; }
};

// A participant on loopback only, discovery by the initial peer 127.0.0.1 (as the bridge's Cyclone configuration)
inline DomainParticipant* loopback_participant(int domain, const char* name) {
    DomainParticipantQos pqos;
    pqos.name(name);
    pqos.transport().use_builtin_transports = false;
    auto udp = std::make_shared<eprosima::fastdds::rtps::UDPv4TransportDescriptor>();
    udp->interfaceWhiteList.push_back("127.0.0.1");
    pqos.transport().user_transports.push_back(udp);
    eprosima::fastrtps::rtps::Locator_t peer;
    eprosima::fastrtps::rtps::IPLocator::setIPv4(peer, 127, 0, 0, 1);
    pqos.wire_protocol().builtin.initialPeersList.push_back(peer);
    return DomainParticipantFactory::get_instance()->create_participant(domain, pqos);
}

// ROS 2's default profile
template <class Qos>
inline Qos ros_default(Qos qos) {
    qos.reliability().kind = RELIABLE_RELIABILITY_QOS;
    qos.history().kind = KEEP_LAST_HISTORY_QOS;
    qos.history().depth = 10;
    qos.durability().kind = VOLATILE_DURABILITY_QOS;
    return qos;
}

inline int64_t ns_of(int32_t sec, uint32_t nanosec) { return int64_t(sec) * 1000000000 + nanosec; }
