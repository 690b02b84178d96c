// Inputs for the cluster engines users scale out on: a Slurm job-array script and a Kubernetes
// Deployment manifest, each starting `criticvla worker --connect ENDPOINT` processes that join a
// coordinator started with `criticvla campaign run SPEC --db FILE --bind tcp://*:PORT`.
// We only generate the text; nothing here talks to Slurm or Kubernetes.
//
// Contract: the output is complete (sbatch FILE / kubectl apply -f FILE), deterministic for the
// same inputs, names derived from the campaign name are sanitised for each engine, and CURVE key
// paths are passed through as given (they are paths on the cluster nodes / in the pod).
#pragma once
#include <string>

#include "coordinator/spec.h"

namespace cvla {

struct LauncherOptions {
  std::string connect;        // tcp://HOST:PORT of the coordinator, as the workers see it
  int workers = 0;            // array size / replicas; 0: min(jobs, 32)
  std::string exe = "criticvla";
  double idle_exit_s = 900;   // a worker exits after this long without a coordinator
  // CURVE (remote workers): worker secret key and coordinator public key.
  std::string curve_secret, curve_server;  // Slurm: file paths on the nodes
  std::string curve_k8s_secret;            // Kubernetes: name of a Secret holding worker.secret + coordinator.pub
  // Slurm
  std::string partition, time_limit = "24:00:00", mem = "2G";
  // Kubernetes
  std::string image = "criticvla:latest", k8s_namespace;
};

int planned_jobs(const CampaignSpec& spec);
std::string slurm_script(const CampaignSpec& spec, const LauncherOptions& o);
std::string k8s_manifest(const CampaignSpec& spec, const LauncherOptions& o);

}  // namespace cvla
