#pragma once
// N simulated ranks in one process. Each rank gets an endpoint; send() calls the destination's
// handler directly on the sending thread (the handler only queues work), so no thread of its own.

#include "composite/transport.h"

#include <condition_variable>
#include <memory>
#include <mutex>
#include <vector>

namespace tessera::composite {

class InProcessHub {
  public:
    explicit InProcessHub(int num_ranks);
    ~InProcessHub();
    int num_ranks() const;
    // The endpoint of `rank`; owned by the hub.
    Transport& endpoint(int rank);

  private:
    class Endpoint;
    friend class Endpoint;
    struct Shared;
    std::unique_ptr<Shared> shared_;
    std::vector<std::unique_ptr<Endpoint>> endpoints_;
};

}  // namespace tessera::composite
