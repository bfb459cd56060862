# SLAMuZero RayCluster for KubeRay (operator >= 1.1, ray.io/v1).
#   kubectl create secret generic slamuzero-ray-auth --from-literal=token="$(openssl rand -hex 32)"
#   kubectl create secret generic slamuzero-redis --from-literal=password="$(openssl rand -hex 24)"
#   kubectl apply -f deploy/kuberay/raycluster.yaml
#   kubectl port-forward svc/slamuzero-head-svc 8265:8265      # dashboard on 127.0.0.1:8265 only
# Then submit training with raycluster-job.yaml's RayJob, or `slamuzero train --address auto` in the head.
#
# Groups: the head (no training work: num-cpus 0), "rollout" CPU workers that offer the custom
# resource `rollout` (actors.resources), and "learner" GPU workers that offer `learner`
# (run.learner.resources) -- the same placement as docker-compose.yml, by config, not code.
# Every pod gets the cluster's token from the secret (Ray token auth stays on across nodes).
apiVersion: ray.io/v1
kind: RayCluster
metadata:
  name: slamuzero
  labels: {app.kubernetes.io/name: slamuzero}
spec:
  rayVersion: "2.60.0"
  enableInTreeAutoscaling: true
  autoscalerOptions:
    upscalingMode: Default
    idleTimeoutSeconds: 300
    resources:
      limits: {cpu: "500m", memory: 512Mi}
      requests: {cpu: "500m", memory: 512Mi}
    env:
      - {name: RAY_AUTH_MODE, value: token}
      - name: RAY_AUTH_TOKEN
        valueFrom: {secretKeyRef: {name: slamuzero-ray-auth, key: token}}
  headGroupSpec:
    serviceType: ClusterIP          # not LoadBalancer: reach the dashboard with kubectl port-forward
    rayStartParams:
      num-cpus: "0"
      dashboard-host: "0.0.0.0"     # inside the pod network; the Service is cluster-internal
      metrics-export-port: "8080"
    template:
      spec:
        containers:
          - name: ray-head
            image: slamuzero:cpu
            resources:
              limits: {cpu: "2", memory: 8Gi}
              requests: {cpu: "2", memory: 8Gi}
            ports:
              - {containerPort: 6379, name: gcs-server}
              - {containerPort: 8265, name: dashboard}
              - {containerPort: 10001, name: client}
              - {containerPort: 8080, name: metrics}
            env: &ray-env
              - {name: RAY_AUTH_MODE, value: token}
              - name: RAY_AUTH_TOKEN
                valueFrom: {secretKeyRef: {name: slamuzero-ray-auth, key: token}}
              - name: SLAMUZERO_REDIS_PASSWORD
                valueFrom: {secretKeyRef: {name: slamuzero-redis, key: password, optional: true}}
            volumeMounts:
              - {name: shm, mountPath: /dev/shm}
        volumes:
          - name: shm
            emptyDir: {medium: Memory, sizeLimit: 4Gi}
  workerGroupSpecs:
    - groupName: rollout
      replicas: 2
      minReplicas: 1
      maxReplicas: 16
      rayStartParams:
        resources: '"{\"rollout\": 4}"'
        metrics-export-port: "8080"
      template:
        spec:
          containers:
            - name: ray-worker
              image: slamuzero:cpu
              resources:
                limits: {cpu: "4", memory: 8Gi}
                requests: {cpu: "4", memory: 8Gi}
              env: *ray-env
              volumeMounts:
                - {name: shm, mountPath: /dev/shm}
          volumes:
            - name: shm
              emptyDir: {medium: Memory, sizeLimit: 2Gi}
    - groupName: learner
      replicas: 1
      minReplicas: 0
      maxReplicas: 1
      rayStartParams:
        resources: '"{\"learner\": 1}"'
        metrics-export-port: "8080"
      template:
        spec:
          containers:
            - name: ray-worker
              image: slamuzero:cuda
              resources:
                limits: {cpu: "8", memory: 32Gi, nvidia.com/gpu: 1}
                requests: {cpu: "8", memory: 32Gi, nvidia.com/gpu: 1}
              env: *ray-env
              volumeMounts:
                - {name: shm, mountPath: /dev/shm}
          volumes:
            - name: shm
              emptyDir: {medium: Memory, sizeLimit: 8Gi}
