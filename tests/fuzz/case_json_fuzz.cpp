// libFuzzer target: any bytes as a case document (the JSON form of ccr.v1.Case,
// what `ccr solve` and every JSON client hand over). What must hold for every
// input: parseCaseJson either returns a case or throws InvalidInput with a
// one-line message (never another exception, a crash or a sanitizer report);
// a case it returns is either refused by validateCase with a field path or
// builds a System; and such a case survives a round trip through caseToJson.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>

#include "ccr/case_io.hpp"
#include "ccr/system.hpp"
#include "ccr/validate.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  ccr::CaseSpec spec;
  try {
    spec = ccr::parseCaseJson(text);
  } catch (const ccr::InvalidInput& e) {
    if (std::string(e.what()).find('\n') != std::string::npos) std::abort();  // one line, always
    return 0;
  }
  if (ccr::validateCase(spec)) return 0;  // refused, with its field
  try {
    const ccr::System system = ccr::System::build(spec);
    (void)system.nominalActuation();
  } catch (const ccr::InvalidInput&) {
    return 0;  // what validateCase cannot see without building (e.g. a degenerate joint)
  }
  // Written out and read back, the case is accepted again.
  try {
    const ccr::CaseSpec again = ccr::parseCaseJson(ccr::caseToJson(spec));
    if (ccr::validateCase(again)) std::abort();
  } catch (const ccr::InvalidInput&) {
    std::abort();
  }
  return 0;
}
