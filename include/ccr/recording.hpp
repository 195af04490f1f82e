// A tracker recording: what a lab's robot did (the commanded actuation, as
// its drivers sent it) and where the tracker saw its sensors, sample by
// sample in time order. The input of a calibration (calibration.hpp);
// written by ccrd --record and ccr record, or by a lab from its own logs.
//
// The format, one sample a line (JSON lines; docs/calibration.md):
//   {"time_s": 0.25,
//    "actuation": [{"insertion_mm": 100, "rotation_rad": 0, "curvature_per_mm": 0.02}, ...],
//    "tracked": [{"robot": "operative", "position_mm": [x, y, z],
//                 "orientation_wxyz": [w, x, y, z]}, ...]}
// `actuation` has one entry per robot, in the case's order; `tracked` has
// any number of entries (at most one per robot), each in the tracker's own
// frame; `orientation_wxyz` may be left out (a 5-DoF sensor, a
// position-only marker). CSV carries the same columns (recordingCsvHeader).
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "ccr/case.hpp"
#include "ccr/math.hpp"

namespace ccr {

/// One sensor's pose as the tracker reports it, in the tracker frame.
struct TrackedPose {
  std::string robot;  ///< the robot the sensor is mounted on
  Vec3 position_mm = Vec3::Zero();
  std::optional<Quat> orientation_wxyz;  ///< absent: position only (unit quaternion when given)
};

struct RecordingSample {
  double time_s = 0.0;
  std::vector<Actuation> actuation;  ///< commanded, one per robot in case order
  std::vector<TrackedPose> tracked;
  int line = 0;  ///< its line in the file read (0: not read from one), for messages
};

struct Recording {
  std::vector<RecordingSample> samples;  ///< time order (never backwards)
};

/// Parses a recording in JSON lines (blank lines are skipped) and checks it
/// against `spec`: one actuation per robot, known robot names (each tracked
/// once a sample), finite numbers, unit quaternions (to 1e-3), times that do
/// not go backwards, at least one sample. Throws InvalidInput whose path
/// names the line and field ("line 12: tracked[0].position_mm[2]").
Recording parseRecordingJsonl(const std::string& text, const CaseSpec& spec);

/// The same samples as CSV: a header line of recordingCsvHeader's columns,
/// then one line a sample; an empty cell leaves a tracked value out (the
/// whole position: that robot not tracked in the sample; the orientation: a
/// position-only sensor). Same checks and errors as the JSON form.
Recording parseRecordingCsv(const std::string& text, const CaseSpec& spec);

/// Reads a recording file: CSV when its name ends in ".csv", else JSON lines.
/// An unreadable file is an InvalidInput naming the path.
Recording loadRecordingFile(const std::string& path, const CaseSpec& spec);

/// One JSON line for `sample` (no newline), in the format parseRecordingJsonl
/// reads; numbers printed to round-trip exactly.
std::string recordingLine(const RecordingSample& sample);

/// The CSV header for `spec`'s robots: time_s, actuation[i].insertion_mm,
/// actuation[i].rotation_rad, actuation[i].curvature_per_mm for each robot i,
/// then tracked.ROBOT.position_mm[0..2] and tracked.ROBOT.orientation_wxyz[0..3]
/// for each robot (no newline).
std::string recordingCsvHeader(const CaseSpec& spec);

/// One CSV line for `sample` under recordingCsvHeader(spec) (no newline).
std::string recordingCsvLine(const RecordingSample& sample, const CaseSpec& spec);

}  // namespace ccr
