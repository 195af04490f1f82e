// libFuzzer target: any bytes as a serialised ccr.v1.Case, the request path
// of the gRPC service (ccrd parses the wire message, then caseFromProto and
// validateCase, then builds the System). What must hold for every input: a
// message that parses is either refused with InvalidInput naming a field or
// validates and builds; nothing else escapes, nothing crashes.
#include <cstddef>
#include <cstdint>
#include <cstdlib>

#include "ccr/case_io.hpp"
#include "ccr/system.hpp"
#include "ccr/v1/ccr.pb.h"
#include "ccr/validate.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  ccr::v1::Case message;
  if (!message.ParseFromArray(data, static_cast<int>(size))) return 0;
  ccr::CaseSpec spec;
  try {
    spec = ccr::caseFromProto(message);
  } catch (const ccr::InvalidInput&) {
    return 0;
  }
  if (ccr::validateCase(spec)) return 0;
  try {
    (void)ccr::System::build(spec);
  } catch (const ccr::InvalidInput&) {
  }
  return 0;
}
