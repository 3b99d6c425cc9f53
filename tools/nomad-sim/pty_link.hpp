// nomad-sim's serial side: a pseudo-terminal the host opens like a real
// serial port, bytes delivered at the emulated line rate (10 bits per byte at
// the configured baud), and injected faults: dropped bytes, flipped bits,
// delayed replies, and hang-ups after which the pty comes back (at a new
// /dev/pts number; the optional symlink follows it).
#pragma once

#include <cstdint>
#include <random>
#include <string>

namespace sim {

struct Faults {
  double drop_bytes = 0.0;  // probability that a reply byte is lost
  double flip_bits = 0.0;   // probability that a reply byte has one bit flipped
  int delay_ms = 0;         // extra delay before every reply
  double hangup_at_s = 0.0; // 0: never
  double hangup_for_s = 1.0;
};

class PtyLink {
 public:
  PtyLink(int baud, Faults faults, uint64_t seed, std::string link_path);
  ~PtyLink();

  // Creates the pty (and symlink); returns the slave's path, empty on error.
  std::string open(std::string& error);
  void close();
  int master_fd() const { return master_; }

  // Emulated time for n bytes on the line.
  double line_seconds(std::size_t n) const { return baud_ > 0 ? static_cast<double>(n) * 10.0 / baud_ : 0.0; }
  // Writes a reply byte by byte at the line rate, with faults applied.
  // Returns false when the pty is gone.
  bool send(const uint8_t* data, std::size_t n);

  const Faults& faults() const { return faults_; }
  uint64_t bytes_dropped() const { return dropped_; }
  uint64_t bytes_flipped() const { return flipped_; }

 private:
  int baud_;
  Faults faults_;
  std::mt19937_64 rng_;
  std::uniform_real_distribution<double> unit_{0.0, 1.0};
  std::string link_path_;
  int master_ = -1;
  int slave_ = -1;  // kept open so the line stays up between host sessions
  uint64_t dropped_ = 0;
  uint64_t flipped_ = 0;
};

}  // namespace sim
