#include "bag_check.hpp"

#include <bzlib.h>
#include <roslz4/lz4s.h>

#include <cstring>
#include <fstream>
#include <map>
#include <set>
#include <string>
#include <string_view>
#include <vector>

#include "trocar/common/status.hpp"

// The ROS bag format 2.0 (wiki.ros.org/Bags/Format/2.0): a version line "#ROSBAG V2.0\n", then
// records. A record is header_len (uint32 little-endian), a header of fields (field_len, then
// "name=value"; the field `op` says which record), data_len and the data. The bag header (op 3) comes
// first and gives the index position, where the connection records (op 7) and chunk infos (op 6)
// are. Chunks (op 5) hold message data (op 2) and connection records, compressed or not; each is
// followed by index data records (op 4) giving the offsets of its messages in the uncompressed chunk.

namespace trocar::roslink {
namespace {

namespace fs = std::filesystem;

enum Op : unsigned char { kMessage = 0x02, kBagHeader = 0x03, kIndex = 0x04, kChunk = 0x05, kChunkInfo = 0x06, kConnection = 0x07 };

std::uint32_t U32(std::string_view b, std::size_t at) {
  std::uint32_t v = 0;
  for (int i = 3; i >= 0; --i) v = (v << 8) | static_cast<unsigned char>(b[at + static_cast<std::size_t>(i)]);
  return v;
}

std::uint64_t U64(std::string_view b, std::size_t at) {
  return static_cast<std::uint64_t>(U32(b, at)) | (static_cast<std::uint64_t>(U32(b, at + 4)) << 32);
}

class Checker {
 public:
  Checker(const fs::path& bag, const BagLimits& limits) : bag_(bag), limits_(limits) {}

  [[noreturn]] void Fail(std::uint64_t offset, const std::string& what) const {
    throw ConfigError(bag_.string() + ": not a well-formed ROS bag: " + what + " (byte " + std::to_string(offset) + ")");
  }

  // A record's header fields, each name once.
  using Fields = std::map<std::string, std::string, std::less<>>;
  Fields ParseFields(std::string_view h, std::uint64_t offset) const {
    Fields f;
    std::size_t at = 0;
    while (at < h.size()) {
      if (h.size() - at < 4) Fail(offset + at, "a header field's length is cut off");
      const std::uint32_t len = U32(h, at);
      at += 4;
      if (len > h.size() - at) Fail(offset + at - 4, "a header field of " + std::to_string(len) + " bytes runs past its header");
      const std::string_view field = h.substr(at, len);
      const auto eq = field.find('=');
      if (eq == std::string_view::npos || eq == 0) Fail(offset + at, "a header field without name=value");
      if (!f.emplace(std::string(field.substr(0, eq)), std::string(field.substr(eq + 1))).second) {
        Fail(offset + at, "header field '" + std::string(field.substr(0, eq)) + "' given twice");
      }
      at += len;
    }
    return f;
  }

  const std::string& Field(const Fields& f, std::string_view name, std::size_t bytes, std::uint64_t offset) const {
    const auto it = f.find(name);
    if (it == f.end()) Fail(offset, "record without its '" + std::string(name) + "' field");
    if (bytes != 0 && it->second.size() != bytes) {
      Fail(offset, "field '" + std::string(name) + "' has " + std::to_string(it->second.size()) + " bytes, not " +
                       std::to_string(bytes));
    }
    return it->second;
  }

  unsigned char OpOf(const Fields& f, std::uint64_t offset) const { return static_cast<unsigned char>(Field(f, "op", 1, offset)[0]); }

  void Run() {
    std::error_code ec;
    size_ = fs::file_size(bag_, ec);
    if (ec) throw ConfigError(bag_.string() + ": cannot read (" + ec.message() + ")");
    in_.open(bag_, std::ios::binary);
    if (!in_) throw ConfigError(bag_.string() + ": cannot read");
    static constexpr std::string_view kVersion = "#ROSBAG V2.0\n";
    const std::string line = Read(0, std::min<std::uint64_t>(size_, kVersion.size()));
    if (line != kVersion) Fail(0, "no '#ROSBAG V2.0' line (trocar reads bag format 2.0, ROS 1's since 2010)");
    std::uint64_t at = kVersion.size();
    std::uint64_t index_pos = 0;
    std::uint32_t conn_count = 0, chunk_count = 0;
    std::vector<std::pair<std::uint64_t, unsigned char>> records;  // top-level (offset, op)
    std::set<std::uint32_t> chunk_messages;                        // offsets of the last chunk's records
    bool after_chunk = false;
    std::vector<std::pair<std::uint64_t, std::uint32_t>> index_conns, info_conns;  // (offset, conn) to check
    std::vector<std::pair<std::uint64_t, std::uint64_t>> chunk_refs;               // (offset, chunk_pos)
    std::set<std::uint64_t> chunk_starts;
    while (at < size_) {
      const std::uint64_t start = at;
      const Fields f = ReadRecordHeader(&at);
      const unsigned char op = OpOf(f, start);
      const std::uint32_t data_len = U32(Read(at, 4, "data length"), 0);
      at += 4;
      if (data_len > size_ - at) Fail(start, "record data of " + std::to_string(data_len) + " bytes runs past the end of the file");
      if (records.empty() && op != kBagHeader) Fail(start, "the first record is not the bag header");
      // Data read into memory stays within the chunk budget (a compressed chunk may be a little
      // larger than its content: bz2 adds at most about 1 %).
      const std::uint64_t budget = op == kConnection ? limits_.max_header_bytes
                                                      : limits_.max_chunk_bytes + limits_.max_chunk_bytes / 64 + 4096;
      if (op != kBagHeader && data_len > budget) {
        Fail(start, "record data of " + std::to_string(data_len) + " bytes, more than the " + std::to_string(budget) +
                        " bytes such a record may have");
      }
      records.emplace_back(start, op);
      switch (op) {
        case kBagHeader: {
          if (records.size() != 1) Fail(start, "a second bag header");
          index_pos = U64(Field(f, "index_pos", 8, start), 0);
          conn_count = U32(Field(f, "conn_count", 4, start), 0);
          chunk_count = U32(Field(f, "chunk_count", 4, start), 0);
          if (f.count("encryptor") != 0 && !f.at("encryptor").empty() && f.at("encryptor") != "rosbag/NoEncryptor") {
            Fail(start, "encrypted bag (encryptor " + f.at("encryptor") + "): trocar reads unencrypted bags only");
          }
          break;
        }
        case kChunk: {
          const std::string& compression = Field(f, "compression", 0, start);
          const std::uint32_t chunk_size = U32(Field(f, "size", 4, start), 0);
          if (chunk_size > limits_.max_chunk_bytes) {
            Fail(start, "a chunk of " + std::to_string(chunk_size) + " bytes uncompressed, more than the " +
                            std::to_string(limits_.max_chunk_bytes >> 20) + " MiB a chunk may have");
          }
          const std::string inner = Decompress(compression, Read(at, data_len, "chunk"), chunk_size, start);
          chunk_messages = WalkChunk(inner, start);
          chunk_starts.insert(start);
          after_chunk = true;
          break;
        }
        case kIndex: {
          if (!after_chunk) Fail(start, "an index record before any chunk");
          if (U32(Field(f, "ver", 4, start), 0) != 1) Fail(start, "index record version is not 1");
          const std::uint32_t count = U32(Field(f, "count", 4, start), 0);
          index_conns.emplace_back(start, U32(Field(f, "conn", 4, start), 0));
          if (static_cast<std::uint64_t>(count) * 12 != data_len) {
            Fail(start, "index record of " + std::to_string(count) + " entries has " + std::to_string(data_len) + " bytes of data");
          }
          const std::string entries = Read(at, data_len, "index");
          for (std::uint32_t i = 0; i < count; ++i) {
            const std::uint32_t offset = U32(entries, std::size_t{12} * i + 8);
            if (chunk_messages.count(offset) == 0) {
              Fail(start, "index entry " + std::to_string(i) + " points at byte " + std::to_string(offset) +
                              " of its chunk, where no record starts");
            }
          }
          break;
        }
        case kChunkInfo: {
          if (U32(Field(f, "ver", 4, start), 0) != 1) Fail(start, "chunk info version is not 1");
          chunk_refs.emplace_back(start, U64(Field(f, "chunk_pos", 8, start), 0));
          Field(f, "start_time", 8, start);
          Field(f, "end_time", 8, start);
          const std::uint32_t count = U32(Field(f, "count", 4, start), 0);
          if (static_cast<std::uint64_t>(count) * 8 != data_len) {
            Fail(start, "chunk info of " + std::to_string(count) + " connections has " + std::to_string(data_len) + " bytes of data");
          }
          const std::string entries = Read(at, data_len, "chunk info");
          for (std::uint32_t i = 0; i < count; ++i) info_conns.emplace_back(start, U32(entries, std::size_t{8} * i));
          break;
        }
        case kConnection:
          CheckConnection(f, Read(at, data_len, "connection"), start);
          break;
        default:
          Fail(start, "record op " + std::to_string(op) + " where a bag has none (ops 3-7 outside chunks)");
      }
      at += data_len;
    }
    if (records.empty()) Fail(at, "no bag header");
    for (const auto& [offset, conn] : index_conns) {
      if (connections_.count(conn) == 0) Fail(offset, "index record of connection " + std::to_string(conn) + ", which the bag does not define");
    }
    for (const auto& [offset, conn] : info_conns) {
      if (connections_.count(conn) == 0) Fail(offset, "chunk info names connection " + std::to_string(conn) + ", which the bag does not define");
    }
    for (const auto& [offset, pos] : chunk_refs) {
      if (chunk_starts.count(pos) == 0) Fail(offset, "chunk info points at byte " + std::to_string(pos) + ", where no chunk starts");
    }
    if (index_pos == 0) return;  // an unindexed bag (a recording cut short): rosbag says so itself
    std::size_t k = 0;
    while (k < records.size() && records[k].first != index_pos) ++k;
    if (k == records.size()) Fail(0, "the bag header's index position " + std::to_string(index_pos) + " is not at a record");
    if (static_cast<std::uint64_t>(conn_count) + chunk_count > records.size() - k) {
      Fail(index_pos, "the bag header counts " + std::to_string(conn_count) + " connections and " + std::to_string(chunk_count) +
                          " chunk infos after its index position, the file has " + std::to_string(records.size() - k) + " records there");
    }
    for (std::uint32_t i = 0; i < conn_count; ++i, ++k) {
      if (records[k].second != kConnection) Fail(records[k].first, "a record other than a connection in the index");
    }
    for (std::uint32_t i = 0; i < chunk_count; ++i, ++k) {
      if (records[k].second != kChunkInfo) Fail(records[k].first, "a record other than a chunk info in the index");
    }
  }

 private:
  std::string Read(std::uint64_t at, std::uint64_t n, const char* what = "record") {
    if (n > size_ || at > size_ - n) Fail(at, std::string(what) + " runs past the end of the file");
    std::string b(n, '\0');
    in_.clear();
    in_.seekg(static_cast<std::streamoff>(at));
    in_.read(b.data(), static_cast<std::streamsize>(n));
    if (!in_) throw ConfigError(bag_.string() + ": cannot read byte " + std::to_string(at));
    return b;
  }

  Fields ReadRecordHeader(std::uint64_t* at) {
    const std::uint64_t start = *at;
    const std::uint32_t len = U32(Read(*at, 4, "record header length"), 0);
    if (len > limits_.max_header_bytes) {
      Fail(start, "a record header of " + std::to_string(len) + " bytes, more than " + std::to_string(limits_.max_header_bytes) + " bytes");
    }
    const std::string header = Read(*at + 4, len, "record header");
    *at += 4 + len;
    return ParseFields(header, start + 4);
  }

  void CheckConnection(const Fields& f, std::string_view data, std::uint64_t offset) {
    const std::uint32_t conn = U32(Field(f, "conn", 4, offset), 0);
    Field(f, "topic", 0, offset);
    if (data.size() > limits_.max_header_bytes) Fail(offset, "a connection header of " + std::to_string(data.size()) + " bytes");
    const Fields c = ParseFields(data, offset);
    for (const char* key : {"type", "md5sum", "message_definition"}) Field(c, key, 0, offset);  // topic: in the record header
    connections_.insert(conn);
  }

  // A chunk's records; returns the offsets where they start (where index entries may point).
  std::set<std::uint32_t> WalkChunk(std::string_view b, std::uint64_t chunk) {
    std::set<std::uint32_t> starts;
    std::size_t at = 0;
    const auto fail = [&](std::size_t where, const std::string& what) {
      Fail(chunk, "in the chunk, at its byte " + std::to_string(where) + ": " + what);
    };
    while (at < b.size()) {
      starts.insert(static_cast<std::uint32_t>(at));
      if (b.size() - at < 4) fail(at, "a record header length is cut off");
      const std::uint32_t len = U32(b, at);
      if (len > limits_.max_header_bytes || len > b.size() - at - 4) fail(at, "a record header of " + std::to_string(len) + " bytes runs past the chunk");
      const Fields f = ParseFields(b.substr(at + 4, len), chunk);
      const unsigned char op = OpOf(f, chunk);
      std::size_t p = at + 4 + len;
      if (b.size() - p < 4) fail(at, "a record's data length is cut off");
      const std::uint32_t data_len = U32(b, p);
      p += 4;
      if (data_len > b.size() - p) fail(at, "record data of " + std::to_string(data_len) + " bytes runs past the chunk");
      if (op == kMessage) {
        Field(f, "conn", 4, chunk);
        Field(f, "time", 8, chunk);
      } else if (op == kConnection) {
        CheckConnection(f, b.substr(p, data_len), chunk);
      } else {
        fail(at, "record op " + std::to_string(op) + " inside a chunk (only messages and connections)");
      }
      at = p + data_len;
    }
    return starts;
  }

  std::string Decompress(const std::string& compression, std::string data, std::uint32_t size, std::uint64_t chunk) {
    if (compression == "none") {
      if (data.size() != size) Fail(chunk, "an uncompressed chunk of " + std::to_string(data.size()) + " bytes says it has " + std::to_string(size));
      return data;
    }
    std::string out;
    if (compression == "bz2") {
      bz_stream s{};
      if (BZ2_bzDecompressInit(&s, 0, 0) != BZ_OK) throw ConfigError(bag_.string() + ": bz2 decompressor unavailable");
      out.resize(std::min<std::size_t>(size, 1u << 20));
      s.next_in = data.data();
      s.avail_in = static_cast<unsigned>(data.size());
      int rc = BZ_OK;
      std::size_t produced = 0;
      char spare = 0;  // once the stated size is reached: one more byte would be too many
      while (rc == BZ_OK) {
        if (produced == out.size() && out.size() < size) out.resize(std::min<std::size_t>(size, out.size() * 2));
        const bool full = produced == out.size();
        s.next_out = full ? &spare : out.data() + produced;
        s.avail_out = full ? 1u : static_cast<unsigned>(out.size() - produced);
        rc = BZ2_bzDecompress(&s);
        if (full) {
          if (s.avail_out == 0) rc = BZ_DATA_ERROR;  // longer than stated
        } else {
          produced = out.size() - s.avail_out;
        }
        if (rc == BZ_OK && s.avail_in == 0 && s.avail_out != 0) break;  // input ended before the stream
      }
      BZ2_bzDecompressEnd(&s);
      if (rc != BZ_STREAM_END || produced != size) {
        Fail(chunk, "a bz2 chunk that does not decompress to the " + std::to_string(size) + " bytes it says");
      }
      return out;
    }
    if (compression == "lz4") {
      // LZ4 expands at most 255-fold: a larger stated size is a wrong one, refused before allocating.
      if (size > 255ull * data.size() + 64) Fail(chunk, "an lz4 chunk of " + std::to_string(data.size()) + " bytes says it holds " + std::to_string(size));
      out.resize(size);
      unsigned int got = size;
      const int rc = roslz4_buffToBuffDecompress(data.data(), static_cast<unsigned>(data.size()), out.data(), &got);
      if (rc != ROSLZ4_OK || got != size) Fail(chunk, "an lz4 chunk that does not decompress to the " + std::to_string(size) + " bytes it says");
      return out;
    }
    Fail(chunk, "chunk compression '" + compression + "' (rosbag writes none, bz2 or lz4)");
  }

  fs::path bag_;
  BagLimits limits_;
  std::ifstream in_;
  std::uint64_t size_ = 0;
  std::set<std::uint32_t> connections_;
};

}  // namespace

void CheckBagStructure(const fs::path& bag, const BagLimits& limits) { Checker(bag, limits).Run(); }

}  // namespace trocar::roslink
