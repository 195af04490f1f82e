// The C++ owners of Cyclone entities (idl/ccr_dds/dds_entities.hpp), with a
// real participant on loopback. Domains 180-184 are this file's.
#include <atomic>
#include <condition_variable>
#include <memory>

#include "ccr_dds/dds_entities.hpp"
#include "ccr_dds/dds_topics.hpp"
#include "dds_harness.hpp"

namespace ccr::test {
namespace {

/// Sets `destroyed` when the callback that holds it is freed.
struct Sentinel {
  explicit Sentinel(std::atomic<bool>& flag) : destroyed(flag) {}
  ~Sentinel() { destroyed = true; }
  std::atomic<bool>& destroyed;
};

// A reader replaced (or cleared with `= {}`) while its data callback runs on a
// receive thread: the callback must outlive that run. dds_delete waits for a
// running listener, so the entity has to go before the callback it calls.
TEST(DdsEntities, AReaderReplacedWhileItsCallbackRunsKeepsTheCallbackToItsEnd) {
  dds::Participant participant(180);
  dds::Topic topic(participant, ccr_ActuatorState_desc, dds::kActuatorTopic);
  dds::Writer<ccr_ActuatorState> writer(participant, topic, dds::actuatorQos());
  dds::Reader<ccr_ActuatorState> reader(participant, topic, dds::actuatorQos());

  std::mutex mutex;
  std::condition_variable changed;
  bool in_callback = false, replacing = false;
  std::atomic<bool> destroyed{false}, freed_while_running{false}, callback_done{false};
  auto sentinel = std::make_shared<Sentinel>(destroyed);
  reader.listen([&, sentinel, &r = reader] {
    std::unique_lock<std::mutex> lock(mutex);
    if (in_callback) return;  // the first arrival alone
    int taken = 0;
    r.takeEach([&](const ccr_ActuatorState&, const dds_sample_info_t&) { ++taken; });
    if (taken == 0) return;
    in_callback = true;
    changed.notify_all();
    changed.wait(lock, [&] { return replacing; });
    lock.unlock();
    // The owner is inside its assignment now; give it time to free what it would.
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    freed_while_running = destroyed.load();
    callback_done = true;
  });
  sentinel.reset();  // the callback's copy is the last one

  ASSERT_TRUE(writer.waitForReaders(1, std::chrono::seconds(10)));
  const std::string robot = "operative";
  ccr_ActuatorState s{};
  s.robot_id = const_cast<char*>(robot.c_str());
  // Delivery in one process runs the reader's listener on the writing
  // thread, so the write has a thread of its own.
  dds_return_t written = DDS_RETCODE_ERROR;
  std::thread writing([&] { written = writer.write(s); });
  {
    std::unique_lock<std::mutex> lock(mutex);
    const bool arrived = changed.wait_for(lock, std::chrono::seconds(10), [&] { return in_callback; });
    replacing = true;  // also lets a late callback go, so that the writing thread ends
    changed.notify_all();
    if (!arrived) {
      lock.unlock();
      writing.join();
      FAIL() << "the sample never reached the reader's callback";
    }
  }
  reader = {};
  writing.join();
  EXPECT_EQ(written, DDS_RETCODE_OK);
  EXPECT_TRUE(callback_done) << "the assignment returned before the running callback did";
  EXPECT_FALSE(freed_while_running) << "the callback was freed while it ran";
  EXPECT_TRUE(destroyed) << "the replaced reader still holds its callback";
}

}  // namespace
}  // namespace ccr::test
