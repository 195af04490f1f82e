// Thin C++ RAII wrappers around Cyclone DDS 0.10.2's C API (Debian ships no
// C++ binding): every entity is deleted exactly once by its owner, QoS are
// built by name, samples are taken as loans (no copy, no allocation per
// take). Used by the bridge in ccrd and by the DDS tools and tests.
//
//   ccr::dds::Participant participant(domain);
//   ccr::dds::Topic topic(participant, ccr_ActuatorState_desc, "ccr/actuator_state");
//   ccr::dds::Writer<ccr_ActuatorState> writer(participant, topic, ccr::dds::actuatorQos());
//   writer.write(sample);
#pragma once

#include <dds/dds.h>

#include <chrono>
#include <functional>
#include <memory>
#include <stdexcept>
#include <string>
#include <thread>
#include <utility>
#include <vector>

namespace ccr::dds {

/// A DDS call failed; the message names the call and Cyclone's reason.
struct DdsError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

inline dds_entity_t check(dds_entity_t result, const char* what) {
  if (result < 0) throw DdsError(std::string(what) + ": " + dds_strretcode(result));
  return result;
}

/// Owns one entity handle (dds_delete also deletes its children).
class Entity {
 public:
  Entity() = default;
  explicit Entity(dds_entity_t handle) : handle_(handle) {}
  Entity(const Entity&) = delete;
  Entity& operator=(const Entity&) = delete;
  Entity(Entity&& o) noexcept : handle_(std::exchange(o.handle_, 0)) {}
  Entity& operator=(Entity&& o) noexcept {
    if (this != &o) {
      reset();
      handle_ = std::exchange(o.handle_, 0);
    }
    return *this;
  }
  ~Entity() { reset(); }
  void reset() {
    if (handle_ > 0) dds_delete(handle_);
    handle_ = 0;
  }
  dds_entity_t handle() const { return handle_; }

 private:
  dds_entity_t handle_ = 0;
};

/// A QoS policy set, built by chaining: Qos().reliable().keepLast(1).
class Qos {
 public:
  Qos() : qos_(dds_create_qos()) {}
  Qos(const Qos& o) : qos_(dds_create_qos()) { dds_copy_qos(qos_, o.qos_); }
  Qos& operator=(const Qos& o) {
    if (this != &o) dds_copy_qos(qos_, o.qos_);
    return *this;
  }
  ~Qos() { dds_delete_qos(qos_); }

  Qos& reliable(dds_duration_t max_blocking = DDS_MSECS(100)) {
    dds_qset_reliability(qos_, DDS_RELIABILITY_RELIABLE, max_blocking);
    return *this;
  }
  Qos& bestEffort() {
    dds_qset_reliability(qos_, DDS_RELIABILITY_BEST_EFFORT, 0);
    return *this;
  }
  Qos& keepLast(int32_t depth) {
    dds_qset_history(qos_, DDS_HISTORY_KEEP_LAST, depth);
    return *this;
  }
  Qos& volatileDurability() {
    dds_qset_durability(qos_, DDS_DURABILITY_VOLATILE);
    return *this;
  }
  Qos& transientLocal() {
    dds_qset_durability(qos_, DDS_DURABILITY_TRANSIENT_LOCAL);
    return *this;
  }
  Qos& deadline(dds_duration_t period) {
    dds_qset_deadline(qos_, period);
    return *this;
  }
  Qos& livelinessAutomatic(dds_duration_t lease) {
    dds_qset_liveliness(qos_, DDS_LIVELINESS_AUTOMATIC, lease);
    return *this;
  }
  /// Plain CDR (XCDR1) only, as ROS 2 (rmw_cyclonedds) writes and expects.
  Qos& xcdr1() {
    const dds_data_representation_id_t xcdr1 = DDS_DATA_REPRESENTATION_XCDR1;
    dds_qset_data_representation(qos_, 1, &xcdr1);
    return *this;
  }
  const dds_qos_t* get() const { return qos_; }

 private:
  dds_qos_t* qos_;
};

class Participant {
 public:
  /// Joins `domain` with the configuration of CYCLONEDDS_URI (or Cyclone's
  /// defaults); throws DdsError (e.g. no free participant index).
  explicit Participant(dds_domainid_t domain)
      : entity_(check(dds_create_participant(domain, nullptr, nullptr), "dds_create_participant")) {}
  dds_entity_t handle() const { return entity_.handle(); }

 private:
  Entity entity_;
};

class Topic {
 public:
  Topic(const Participant& participant, const dds_topic_descriptor_t& descriptor, const std::string& name,
        const Qos& qos = Qos())
      : entity_(check(dds_create_topic(participant.handle(), &descriptor, name.c_str(), qos.get(), nullptr),
                      "dds_create_topic")),
        name_(name) {}
  dds_entity_t handle() const { return entity_.handle(); }
  const std::string& name() const { return name_; }

 private:
  Entity entity_;
  std::string name_;
};

/// A typed writer. write() copies the sample into Cyclone's serialised form
/// at once, so the caller's buffers may be reused as soon as it returns.
template <class T>
class Writer {
 public:
  Writer() = default;
  Writer(const Participant& participant, const Topic& topic, const Qos& qos)
      : entity_(check(dds_create_writer(participant.handle(), topic.handle(), qos.get(), nullptr),
                      ("dds_create_writer " + topic.name()).c_str())) {}
  /// DDS_RETCODE_OK (0) or a negative Cyclone return code.
  dds_return_t write(const T& sample) const { return dds_write(entity_.handle(), &sample); }
  /// Matched readers now.
  uint32_t matched() const {
    dds_publication_matched_status_t status{};
    if (dds_get_publication_matched_status(entity_.handle(), &status) < 0) return 0;
    return status.current_count;
  }
  /// Waits until at least `count` readers match, up to `timeout`.
  bool waitForReaders(uint32_t count, std::chrono::milliseconds timeout) const {
    const auto until = std::chrono::steady_clock::now() + timeout;
    while (matched() < count) {
      if (std::chrono::steady_clock::now() >= until) return false;
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    return true;
  }
  /// Waits until every matched reliable reader has acknowledged what was
  /// written (before deleting the writer, or the last samples may be lost).
  void waitForAcks(dds_duration_t timeout) const { dds_wait_for_acks(entity_.handle(), timeout); }
  dds_entity_t handle() const { return entity_.handle(); }
  explicit operator bool() const { return entity_.handle() > 0; }

 private:
  Entity entity_;
};

/// A typed reader, with an optional data-available callback (run on one of
/// Cyclone's receive threads: it must be short and must not block).
template <class T>
class Reader {
 public:
  using Callback = std::function<void()>;
  Reader() = default;
  Reader(const Participant& participant, const Topic& topic, const Qos& qos)
      : entity_(check(dds_create_reader(participant.handle(), topic.handle(), qos.get(), nullptr),
                      ("dds_create_reader " + topic.name()).c_str())) {}
  Reader(Reader&&) noexcept = default;
  /// Deletes this reader's entity before its callbacks: a listener callback
  /// may be running on a receive thread until dds_delete returns, and the
  /// memberwise move would free the callbacks first (they are declared first).
  Reader& operator=(Reader&& o) noexcept {
    if (this != &o) {
      entity_ = std::move(o.entity_);
      callbacks_ = std::move(o.callbacks_);
    }
    return *this;
  }

  /// Calls `on_data` whenever samples arrive (once at once too, for those that
  /// came between the reader's creation and this call) and
  /// `on_writer_lost(publication_handle)` when a matched writer stops being
  /// alive (deleted, or its lease expired).
  void listen(Callback on_data, std::function<void(dds_instance_handle_t)> on_writer_lost = nullptr) {
    callbacks_ = std::make_unique<Callbacks>(Callbacks{std::move(on_data), std::move(on_writer_lost)});
    dds_listener_t* listener = dds_create_listener(callbacks_.get());
    dds_lset_data_available(listener, [](dds_entity_t, void* arg) {
      auto* c = static_cast<Callbacks*>(arg);
      if (c->on_data) c->on_data();
    });
    dds_lset_liveliness_changed(listener,
                                [](dds_entity_t, const dds_liveliness_changed_status_t status, void* arg) {
                                  // alive -> not alive (lease expired) and alive -> deleted both lower
                                  // the alive count; not alive -> deleted does not (already reported).
                                  auto* c = static_cast<Callbacks*>(arg);
                                  if (c->on_writer_lost && status.alive_count_change < 0)
                                    c->on_writer_lost(status.last_publication_handle);
                                });
    check(dds_set_listener(entity_.handle(), listener), "dds_set_listener");
    dds_delete_listener(listener);
    if (callbacks_->on_data) callbacks_->on_data();
  }

  /// Takes up to `max` samples (loaned: no copy) and calls f(sample, info)
  /// for each valid one; returns how many were taken (valid or not).
  template <class F>
  int takeEach(F&& f, int max = 32) const {
    constexpr int kBatch = 32;
    void* samples[kBatch];
    dds_sample_info_t infos[kBatch];
    int total = 0;
    while (total < max) {
      samples[0] = nullptr;
      const dds_return_t n = dds_take(entity_.handle(), samples, infos, kBatch, kBatch);
      if (n <= 0) break;
      for (int i = 0; i < n; ++i)
        if (infos[i].valid_data) f(*static_cast<const T*>(samples[i]), infos[i]);
      dds_return_loan(entity_.handle(), samples, n);
      total += n;
      if (n < kBatch) break;
    }
    return total;
  }
  /// Matched writers now.
  uint32_t matched() const {
    dds_subscription_matched_status_t status{};
    if (dds_get_subscription_matched_status(entity_.handle(), &status) < 0) return 0;
    return status.current_count;
  }
  dds_entity_t handle() const { return entity_.handle(); }

 private:
  struct Callbacks {
    Callback on_data;
    std::function<void(dds_instance_handle_t)> on_writer_lost;
  };
  // Declared before the entity: the reader (and its listener) goes first.
  std::unique_ptr<Callbacks> callbacks_;
  Entity entity_;
};

/// A waitset on the data of one or more readers (the tools' event loops).
class WaitSet {
 public:
  explicit WaitSet(const Participant& participant)
      : entity_(check(dds_create_waitset(participant.handle()), "dds_create_waitset")) {}
  /// Wakes wait() when `reader` has unread samples.
  void attachData(dds_entity_t reader) {
    conditions_.emplace_back(
        check(dds_create_readcondition(reader, DDS_ANY_STATE), "dds_create_readcondition"));
    check(dds_waitset_attach(entity_.handle(), conditions_.back().handle(), reader), "dds_waitset_attach");
  }
  /// Returns the number of triggered conditions (0 on timeout).
  int wait(dds_duration_t timeout) const { return dds_waitset_wait(entity_.handle(), nullptr, 0, timeout); }

 private:
  Entity entity_;
  std::vector<Entity> conditions_;
};

/// Nanoseconds of CLOCK_REALTIME: the clock of every timestamp on ccr's
/// topics (one clock across the processes of one host, and across hosts that
/// run PTP/NTP).
inline int64_t nowNs() { return dds_time(); }

}  // namespace ccr::dds
