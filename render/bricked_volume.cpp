#include "render/bricked_volume.h"

#include "render/detail/voxel_file.h"
#include "runtime/check.h"
#include "runtime/input_error.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <sys/uio.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cmath>
#include <cstring>

namespace tessera::render {
namespace {

constexpr char kMagic[8] = {'T', 'E', 'S', 'S', 'B', 'R', 'I', 'K'};
constexpr std::uint32_t kVersion = 1;
constexpr std::int64_t kHeaderBytes = 112;
constexpr std::int64_t kEntryBytes = 32;
constexpr std::int64_t kAlignment = 4096;

std::int64_t align_up(std::int64_t v) { return (v + kAlignment - 1) / kAlignment * kAlignment; }

std::uint32_t type_code(ScalarType t) {
    switch (t) {
        case ScalarType::UInt8:
            return 0;
        case ScalarType::UInt16:
            return 1;
        case ScalarType::Float32:
            return 2;
    }
    return 0;
}

// Little-endian field access on a byte buffer (this code runs on little-endian hosts only,
// checked at compile time below, so memcpy is the encoding).
static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__,
              "the .tsb reader assumes a little-endian host");
template <typename T>
T get(const std::vector<std::byte>& b, std::int64_t at) {
    T v;
    std::memcpy(&v, b.data() + at, sizeof(T));
    return v;
}
template <typename T>
void put(std::vector<std::byte>& b, std::int64_t at, T v) {
    std::memcpy(b.data() + at, &v, sizeof(T));
}

std::int64_t voxel_bytes_of(const BlockExtent& e, ScalarType t) {
    const Index3 d = e.voxel_dims();
    return d[0] * d[1] * d[2] * static_cast<std::int64_t>(scalar_size(t));
}

std::int64_t macro_bytes_of(const BlockExtent& e) {
    const Index3 g = macro_grid_of(e);
    return g[0] * g[1] * g[2] * static_cast<std::int64_t>(sizeof(ValueRange));
}

int open_file(const std::string& path) {
    struct stat info {};
    if (::stat(path.c_str(), &info) != 0) {
        throw InputError(
            fmt::format("{}: cannot open bricked volume: {}", path, std::strerror(errno)));
    }
    if (S_ISDIR(info.st_mode)) {
        throw InputError(
            fmt::format("{}: is a directory; expected a bricked volume file (.tsb)", path));
    }
    // O_NONBLOCK, then the type checked on the descriptor: a FIFO must not block the open.
    const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NONBLOCK);
    if (fd < 0) {
        throw InputError(
            fmt::format("{}: cannot open bricked volume: {}", path, std::strerror(errno)));
    }
    if (::fstat(fd, &info) != 0 || !S_ISREG(info.st_mode)) {
        ::close(fd);
        throw InputError(fmt::format(
            "{}: is not a regular file (a FIFO, device or socket); expected a bricked volume "
            "file (.tsb)",
            path));
    }
    ::fcntl(fd, F_SETFL, ::fcntl(fd, F_GETFL) & ~O_NONBLOCK);
    return fd;
}

// The header's description, checked field by field; the layout is built from it.
struct Header {
    VolumeDesc desc;
    Index3 block_size{0, 0, 0};
    std::int64_t num_blocks = 0;
    std::int64_t data_offset = 0;
};

Header parse_header(const std::string& path, const std::vector<std::byte>& b) {
    if (std::memcmp(b.data(), kMagic, 8) != 0) {
        throw InputError(
            fmt::format("{}: not a Tessera bricked volume (no TESSBRIK magic); write one "
                        "with `tessera convert`",
                        path));
    }
    const auto version = get<std::uint32_t>(b, 8);
    if (version != kVersion) {
        throw InputError(fmt::format("{}: bricked format version {}; this build reads version {}",
                                     path, version, kVersion));
    }
    Header h;
    const auto type = get<std::uint32_t>(b, 12);
    if (type > 2) {
        throw InputError(fmt::format(
            "{}: scalar type code {}; expected 0 (uint8), 1 (uint16) or 2 (float32)", path, type));
    }
    h.desc.type = type == 0   ? ScalarType::UInt8
                  : type == 1 ? ScalarType::UInt16
                              : ScalarType::Float32;
    for (int a = 0; a < 3; ++a) {
        h.desc.dims[a] = get<std::int64_t>(b, 16 + 8 * a);
        h.desc.spacing[a] = get<double>(b, 40 + 8 * a);
        h.block_size[a] = get<std::int64_t>(b, 64 + 8 * a);
    }
    for (int a = 0; a < 3; ++a) {
        if (h.desc.dims[a] < 2 || h.desc.dims[a] > (std::int64_t(1) << 31)) {
            throw InputError(
                fmt::format("{}: header dims {}x{}x{}; expected 2 to 2^31 voxels per axis", path,
                            h.desc.dims[0], h.desc.dims[1], h.desc.dims[2]));
        }
        if (h.block_size[a] < 1) {
            throw InputError(
                fmt::format("{}: header block size {}x{}x{}; expected at least 1 cell per axis",
                            path, h.block_size[0], h.block_size[1], h.block_size[2]));
        }
    }
    validate(h.desc, path);
    const auto ghosts = get<std::uint32_t>(b, 88);
    if (ghosts != kGhostVoxels) {
        throw InputError(fmt::format("{}: {} ghost voxels per side; this build reads files with {}",
                                     path, ghosts, kGhostVoxels));
    }
    h.num_blocks = get<std::int64_t>(b, 96);
    h.data_offset = get<std::int64_t>(b, 104);
    return h;
}

}  // namespace

BrickedVolume::BrickedVolume(std::string path)
    : path_(std::move(path)),
      layout_(VolumeDesc{{2, 2, 2}, {1, 1, 1}, ScalarType::UInt8}, {1, 1, 1}) {
    fd_ = open_file(path_);
    try {
        struct stat info {};
        ::fstat(fd_, &info);
        const auto file_bytes = static_cast<std::int64_t>(info.st_size);
        if (file_bytes < kHeaderBytes) {
            throw InputError(
                fmt::format("{}: {} bytes; too short for a bricked volume header ({} bytes)", path_,
                            file_bytes, kHeaderBytes));
        }
        std::vector<std::byte> head(static_cast<size_t>(kHeaderBytes));
        detail::read_exact(fd_, head.data(), kHeaderBytes, 0, path_);
        const Header h = parse_header(path_, head);
        desc_ = h.desc;
        // The table must be in the file before the layout is built: a header of a few bytes can
        // claim 2^24 blocks, whose extents alone take a gigabyte (found by fuzzing).
        if (h.num_blocks < 1 || h.num_blocks > kMaxBlocks ||
            file_bytes < kHeaderBytes + kEntryBytes * h.num_blocks) {
            throw InputError(fmt::format(
                "{}: truncated, or a bad block count: the header says {} blocks; the file's {} "
                "bytes "
                "hold a block table of at most {} (and a file at most 2^24 blocks)",
                path_, h.num_blocks, file_bytes, (file_bytes - kHeaderBytes) / kEntryBytes));
        }
        if (double(h.num_blocks) != BlockLayout::count_blocks(desc_, h.block_size)) {
            throw InputError(fmt::format(
                "{}: header says {} blocks; dims {}x{}x{} with block size {}x{}x{} "
                "give {:.0f}",
                path_, h.num_blocks, desc_.dims[0], desc_.dims[1], desc_.dims[2], h.block_size[0],
                h.block_size[1], h.block_size[2], BlockLayout::count_blocks(desc_, h.block_size)));
        }
        layout_ = BlockLayout(desc_, h.block_size, path_ + " block size");
        const std::int64_t table_end = kHeaderBytes + kEntryBytes * h.num_blocks;
        std::vector<std::byte> table(static_cast<size_t>(kEntryBytes * h.num_blocks));
        detail::read_exact(fd_, table.data(), static_cast<std::int64_t>(table.size()), kHeaderBytes,
                           path_);
        entries_.resize(static_cast<size_t>(h.num_blocks));
        for (std::int32_t id = 0; id < layout_.num_blocks(); ++id) {
            Entry& e = entries_[static_cast<size_t>(id)];
            const std::int64_t at = kEntryBytes * id;
            e.offset = get<std::int64_t>(table, at);
            e.bytes = get<std::int64_t>(table, at + 8);
            e.range = {get<float>(table, at + 16), get<float>(table, at + 20)};
            const std::int64_t expected = voxel_bytes_of(layout_.extent(id), desc_.type);
            if (e.bytes != expected) {
                throw InputError(
                    fmt::format("{}: block {} holds {} bytes; its extent with ghosts needs {}",
                                path_, id, e.bytes, expected));
            }
            const std::int64_t tail = e.bytes + macro_bytes_of(layout_.extent(id));
            // Compared as offset > size - tail, so that a corrupt huge offset cannot overflow.
            if (e.offset < table_end || e.offset > file_bytes - tail) {
                throw InputError(fmt::format(
                    "{}: truncated or corrupt: block {} at byte {} needs {} bytes but the "
                    "file has {} bytes",
                    path_, id, e.offset, tail, file_bytes));
            }
            if (!(e.range.min <= e.range.max)) {
                throw InputError(fmt::format("{}: block {} value range [{}, {}] is not ordered",
                                             path_, id, e.range.min, e.range.max));
            }
        }
    } catch (...) {
        ::close(fd_);
        throw;
    }
}

BrickedVolume::~BrickedVolume() {
    if (fd_ >= 0) ::close(fd_);
}

bool BrickedVolume::is_stored_block(const BlockExtent& e) const {
    if (e.id < 0 || e.id >= layout_.num_blocks()) return false;
    const BlockExtent& s = layout_.extent(e.id);
    return s.voxel_lo == e.voxel_lo && s.voxel_hi == e.voxel_hi && s.cell_lo == e.cell_lo &&
           s.cell_hi == e.cell_hi;
}

std::optional<ValueRange> BrickedVolume::stored_range(const BlockExtent& extent) const {
    if (!is_stored_block(extent)) return std::nullopt;
    return entries_[static_cast<size_t>(extent.id)].range;
}

std::optional<std::vector<ValueRange>> BrickedVolume::stored_macro_ranges(
    const BlockExtent& extent) const {
    if (!is_stored_block(extent)) return std::nullopt;
    const Entry& e = entries_[static_cast<size_t>(extent.id)];
    std::vector<ValueRange> ranges(static_cast<size_t>(macro_bytes_of(extent)) /
                                   sizeof(ValueRange));
    auto* out = reinterpret_cast<std::byte*>(ranges.data());
    const auto total = static_cast<std::int64_t>(ranges.size() * sizeof(ValueRange));
    std::int64_t done = 0;
    while (done < total) {
        const ssize_t n = ::pread(fd_, out + done, static_cast<size_t>(total - done),
                                  static_cast<off_t>(e.offset + e.bytes + done));
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) {
            throw InputError(fmt::format(
                "{}: short read at byte {} (macro-cell ranges of block {}): {}; the file is "
                "truncated or changed while reading",
                path_, e.offset + e.bytes + done, extent.id,
                n < 0 ? std::strerror(errno) : "end of file"));
        }
        done += n;
    }
    return ranges;
}

BlockData BrickedVolume::load_block(const BlockExtent& extent) const {
    if (is_stored_block(extent)) {
        // One preadv: the voxels into the block's storage, the macro ranges into their vector.
        const Entry& e = entries_[static_cast<size_t>(extent.id)];
        BlockData block = allocate_block(extent, desc_.type, false);
        block.range = e.range;
        block.macro_grid = macro_grid_of(extent);
        block.macro_ranges.resize(static_cast<size_t>(macro_bytes_of(extent)) / sizeof(ValueRange));
        iovec parts[2] = {
            {block.storage->data(), static_cast<size_t>(e.bytes)},
            {block.macro_ranges.data(), block.macro_ranges.size() * sizeof(ValueRange)}};
        const std::int64_t total = e.bytes + static_cast<std::int64_t>(parts[1].iov_len);
        std::int64_t done = 0;
        while (done < total) {
            const ssize_t n = ::preadv(fd_, parts, 2, static_cast<off_t>(e.offset + done));
            if (n < 0 && errno == EINTR) continue;
            if (n <= 0) {
                throw InputError(fmt::format(
                    "{}: short read at byte {} (block {}): {}; the file is truncated or "
                    "changed while reading",
                    path_, e.offset + done, extent.id,
                    n < 0 ? std::strerror(errno) : "end of file"));
            }
            done += n;
            // Advance the vectors past what was read (rare: preadv of a regular file reads all).
            std::int64_t skip = n;
            for (iovec& p : parts) {
                const auto take =
                    std::min<std::int64_t>(skip, static_cast<std::int64_t>(p.iov_len));
                p.iov_base = static_cast<std::byte*>(p.iov_base) + take;
                p.iov_len -= static_cast<size_t>(take);
                skip -= take;
            }
        }
        return block;
    }
    BlockData block = allocate_block(extent, desc_.type);
    std::byte* out = block.storage->data();
    // Another decomposition: copy the requested voxels from every stored block that holds some.
    // Stored blocks overlap (ghosts), and overlapping voxels are equal, so any holder will do.
    const auto vb = static_cast<std::int64_t>(scalar_size(desc_.type));
    const Index3 d = extent.voxel_dims();
    std::vector<std::byte> buffer;
    Index3 first{0, 0, 0}, last{0, 0, 0};
    const Index3 bs = layout_.block_size();
    for (int a = 0; a < 3; ++a) {
        // Stored block i holds voxels [i*bs - g, (i+1)*bs + 1 + g): it may hold voxel v if
        // i*bs <= v + g and v < (i+1)*bs + 1 + g.
        first[a] = std::max<std::int64_t>(0, (extent.voxel_lo[a] - 1 - kGhostVoxels) / bs[a]);
        last[a] = std::min<std::int64_t>(layout_.grid()[a] - 1,
                                         (extent.voxel_hi[a] - 1 + kGhostVoxels) / bs[a]);
    }
    for (std::int64_t k = first[2]; k <= last[2]; ++k) {
        for (std::int64_t j = first[1]; j <= last[1]; ++j) {
            for (std::int64_t i = first[0]; i <= last[0]; ++i) {
                const BlockExtent& s = layout_.extent(layout_.id_of({i, j, k}));
                Index3 lo, hi;
                bool empty = false;
                for (int a = 0; a < 3; ++a) {
                    lo[a] = std::max(s.voxel_lo[a], extent.voxel_lo[a]);
                    hi[a] = std::min(s.voxel_hi[a], extent.voxel_hi[a]);
                    empty |= lo[a] >= hi[a];
                }
                if (empty) continue;
                const Entry& e = entries_[static_cast<size_t>(s.id)];
                buffer.resize(static_cast<size_t>(e.bytes));
                detail::read_exact(fd_, buffer.data(), e.bytes, e.offset,
                                   fmt::format("{} (block {})", path_, s.id));
                const Index3 sd = s.voxel_dims();
                const std::int64_t row = (hi[0] - lo[0]) * vb;
                for (std::int64_t z = lo[2]; z < hi[2]; ++z) {
                    for (std::int64_t y = lo[1]; y < hi[1]; ++y) {
                        const std::int64_t src =
                            (lo[0] - s.voxel_lo[0]) +
                            sd[0] * ((y - s.voxel_lo[1]) + sd[1] * (z - s.voxel_lo[2]));
                        const std::int64_t dst =
                            (lo[0] - extent.voxel_lo[0]) +
                            d[0] * ((y - extent.voxel_lo[1]) + d[1] * (z - extent.voxel_lo[2]));
                        std::memcpy(out + dst * vb, buffer.data() + src * vb,
                                    static_cast<size_t>(row));
                    }
                }
            }
        }
    }
    compute_value_ranges(block);
    return block;
}

// ---- BrickedWriter ---------------------------------------------------------------------------

BrickedWriter::BrickedWriter(std::string path, const VolumeDesc& desc, Index3 block_size)
    : path_(std::move(path)), desc_(desc), layout_(desc, block_size, "--block-size") {
    std::int64_t at = align_up(kHeaderBytes + kEntryBytes * layout_.num_blocks());
    for (const BlockExtent& e : layout_.extents()) {
        offsets_.push_back(at);
        at = align_up(at + voxel_bytes_of(e, desc_.type) + macro_bytes_of(e));
    }
    ranges_.resize(static_cast<size_t>(layout_.num_blocks()));
    written_.assign(static_cast<size_t>(layout_.num_blocks()), false);
    temp_ = detail::create_temp_file(path_);
}

BrickedWriter::~BrickedWriter() = default;

void BrickedWriter::write_block(const BlockData& block) {
    const std::int32_t id = block.extent.id;
    TESSERA_CHECK(id >= 0 && id < layout_.num_blocks(), "block id {} outside the layout", id);
    const BlockExtent& e = layout_.extent(id);
    TESSERA_CHECK(e.voxel_lo == block.extent.voxel_lo && e.voxel_hi == block.extent.voxel_hi,
                  "block {} extent does not match the writer's layout", id);
    TESSERA_CHECK(block.type == desc_.type, "block {} type differs from the volume's", id);
    TESSERA_CHECK(block.macro_grid == macro_grid_of(e), "block {} has no macro ranges computed",
                  id);
    const std::int64_t voxel_bytes = voxel_bytes_of(e, desc_.type);
    detail::write_exact(temp_->fd(), block.data, voxel_bytes, offsets_[static_cast<size_t>(id)],
                        temp_->path());
    detail::write_exact(temp_->fd(), block.macro_ranges.data(), macro_bytes_of(e),
                        offsets_[static_cast<size_t>(id)] + voxel_bytes, temp_->path());
    std::lock_guard lock(mutex_);
    ranges_[static_cast<size_t>(id)] = block.range;
    written_[static_cast<size_t>(id)] = true;
}

void BrickedWriter::commit() {
    std::vector<std::byte> head(
        static_cast<size_t>(kHeaderBytes + kEntryBytes * layout_.num_blocks()));
    std::memcpy(head.data(), kMagic, 8);
    put<std::uint32_t>(head, 8, kVersion);
    put<std::uint32_t>(head, 12, type_code(desc_.type));
    for (int a = 0; a < 3; ++a) {
        put<std::int64_t>(head, 16 + 8 * a, desc_.dims[a]);
        put<double>(head, 40 + 8 * a, desc_.spacing[a]);
        put<std::int64_t>(head, 64 + 8 * a, layout_.block_size()[a]);
    }
    put<std::uint32_t>(head, 88, static_cast<std::uint32_t>(kGhostVoxels));
    put<std::int64_t>(head, 96, layout_.num_blocks());
    put<std::int64_t>(head, 104, offsets_.empty() ? 0 : offsets_.front());
    {
        std::lock_guard lock(mutex_);
        for (std::int32_t id = 0; id < layout_.num_blocks(); ++id) {
            TESSERA_CHECK(written_[static_cast<size_t>(id)], "commit() before block {} was written",
                          id);
            const std::int64_t at = kHeaderBytes + kEntryBytes * id;
            put<std::int64_t>(head, at, offsets_[static_cast<size_t>(id)]);
            put<std::int64_t>(head, at + 8, voxel_bytes_of(layout_.extent(id), desc_.type));
            put<float>(head, at + 16, ranges_[static_cast<size_t>(id)].min);
            put<float>(head, at + 20, ranges_[static_cast<size_t>(id)].max);
        }
    }
    detail::write_exact(temp_->fd(), head.data(), static_cast<std::int64_t>(head.size()), 0,
                        temp_->path());
    // The last block may end before its aligned end: the file is as long as its data.
    detail::commit_temp_file(*temp_, path_);
}

}  // namespace tessera::render
