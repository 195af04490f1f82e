// proto_seeds OUT_DIR CASE.json...: each case file as a serialised ccr.v1.Case
// in OUT_DIR, the seed corpus of case_proto_fuzz (what a client puts on the wire).
#include <fstream>
#include <iostream>
#include <string>

#include "ccr/case_io.hpp"
#include "ccr/v1/ccr.pb.h"

int main(int argc, char** argv) {
  if (argc < 3) {
    std::cerr << "usage: proto_seeds OUT_DIR CASE.json...\n";
    return 2;
  }
  for (int i = 2; i < argc; ++i) {
    const std::string name = std::string(argv[i]).substr(std::string(argv[i]).find_last_of('/') + 1);
    std::ofstream out(std::string(argv[1]) + "/" + name + ".pb", std::ios::binary);
    if (!ccr::caseToProto(ccr::loadCaseFile(argv[i])).SerializeToOstream(&out)) return 1;
  }
  return 0;
}
