#pragma once
// What the raw, NRRD and NIfTI readers share: an x-fastest voxel array at a byte offset of a file,
// read one block at a time with pread(), byte-swapped and converted to a Tessera ScalarType on
// load; and the one-time inflation of a gzip stream into an unlinked temporary file, so that
// compressed files can be read per block as well (gzip cannot seek).

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <string_view>

#include "render/block.h"
#include "render/volume.h"
#include "runtime/temp_file.h"

namespace tessera::render::detail {

// The scalar types a volume file may store. uint8, uint16 and float32 load as themselves; the
// others load as Float32 (exact for int8 and int16; int32, uint32 and float64 round to the
// nearest float32).
enum class FileScalar : std::uint8_t {
    Int8,
    UInt8,
    Int16,
    UInt16,
    Int32,
    UInt32,
    Float32,
    Float64
};

// "int8", "uint8", ..., "float32", "float64".
std::string_view to_string(FileScalar type);
std::size_t scalar_size(FileScalar type);
// The ScalarType a file scalar loads as (see FileScalar).
ScalarType load_type(FileScalar type);

// An owned file descriptor, closed on destruction.
class UniqueFd {
  public:
    UniqueFd() = default;
    explicit UniqueFd(int fd) : fd_(fd) {}
    ~UniqueFd();
    UniqueFd(UniqueFd&& other) noexcept : fd_(other.release()) {}
    UniqueFd& operator=(UniqueFd&& other) noexcept;
    int get() const { return fd_; }
    int release() {
        int fd = fd_;
        fd_ = -1;
        return fd;
    }

  private:
    int fd_ = -1;
};

// Opens `path` read-only. Throws InputError naming it if it is missing, unreadable or a
// directory.
UniqueFd open_for_reading(const std::string& path);
// Size of the open file in bytes.
std::int64_t file_size(int fd);
// pread() exactly `size` bytes at `offset`; throws InputError naming `source` on a short read.
void read_exact(int fd, std::byte* dst, std::int64_t size, std::int64_t offset,
                const std::string& source);
// pwrite() exactly `size` bytes at `offset`; throws InputError naming `destination` on failure.
void write_exact(int fd, const void* src, std::int64_t size, std::int64_t offset,
                 const std::string& destination);
// A new temporary file for writing `destination` (runtime/temp_file.h). Throws InputError naming
// `destination` if it cannot be created.
std::unique_ptr<runtime::TempFile> create_temp_file(const std::string& destination);
// fsync()s `temp` and renames it to `destination`. Throws InputError naming both on failure.
void commit_temp_file(runtime::TempFile& temp, const std::string& destination);
// Bytes of dims[0] x dims[1] x dims[2] voxels of `type`; throws InputError naming `source` if
// that overflows 64 bits.
std::int64_t data_bytes(const Index3& dims, FileScalar type, const std::string& source);

// Inflates the gzip stream that starts at byte `offset` of `fd` into a new temporary file that
// is unlinked at once (O_TMPFILE, else mkstemp + unlink) in $TMPDIR, or /tmp when it is unset.
// The first `skip_bytes` inflated bytes are dropped and the next `expected_bytes` kept; the
// stream must hold exactly skip_bytes + expected_bytes. Memory use is a few MiB whatever the
// volume size; the temporary file takes expected_bytes of disk until the returned fd closes.
// Throws InputError naming `source` for data that is not gzip, corrupt, shorter or longer than
// expected, or when the temporary file cannot be written.
UniqueFd inflate_to_temp_file(int fd, std::int64_t offset, std::int64_t skip_bytes,
                              std::int64_t expected_bytes, const std::string& source);

// value * slope + inter, computed in double and stored as float32.
struct LinearScale {
    double slope = 1;
    double inter = 0;
};

// Where the voxels lie in a file and how they are stored.
struct VoxelLayout {
    Index3 dims{0, 0, 0};
    FileScalar type = FileScalar::UInt8;
    bool big_endian = false;
    std::int64_t offset = 0;  // byte offset of voxel (0, 0, 0)
    // When set, voxels load as Float32 scaled values whatever their file type.
    std::optional<LinearScale> scale;
};

// Reads blocks of a voxel array from an open file. Immutable after construction, so
// load_block() may be called from any number of threads at once (pread() shares no offset).
class VoxelFile {
  public:
    // Takes ownership of `fd`. Throws InputError naming `source` unless the file holds exactly
    // layout.offset + the voxels' bytes (`offset_what` says what the offset bytes are, e.g.
    // "header bytes", for the message).
    VoxelFile(UniqueFd fd, std::string source, VoxelLayout layout, std::string_view offset_what);

    // The ScalarType blocks are returned in.
    ScalarType output_type() const { return output_type_; }
    // The voxels extent.voxel_lo..voxel_hi, x fastest, with value ranges computed. Throws
    // InputError naming the source on a short read.
    BlockData load_block(const BlockExtent& extent) const;

  private:
    UniqueFd fd_;
    std::string source_;
    VoxelLayout layout_;
    ScalarType output_type_;
};

}  // namespace tessera::render::detail
