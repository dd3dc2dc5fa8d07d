; Streams of the coffee task (spec §4.7). pour and scoop are the learned samplers of ch. 3;
; the others are hand-written generators and functions.
(define (stream kitchen-coffee)
  (:stream sample-grasp
    :inputs (?o) :domain (graspable ?o)
    :outputs (?g) :certified (grasp ?o ?g))
  ; approach pose above the grasp and the descending control
  (:stream grasp-control
    :inputs (?gr ?o ?p ?g) :domain (and (gripper ?gr) (pose ?o ?p) (grasp ?o ?g))
    :outputs (?q ?c)
    :certified (and (freepose ?gr ?q) (holdpose ?gr ?q ?o ?g) (control ?c)
                    (cangrasp ?gr ?q ?o ?p ?g ?c)))
  ; gripper pose holding cup ?o under the faucet
  (:stream fill-pose
    :inputs (?gr ?o ?g) :domain (and (gripper ?gr) (cup ?o) (grasp ?o ?g))
    :outputs (?q) :certified (and (holdpose ?gr ?q ?o ?g) (belowfaucet ?gr ?q ?o ?g)))
  ; learned: where to hold ?o (held with ?g) to pour into ?t standing at ?pt
  (:stream sample-pour
    :inputs (?gr ?o ?g ?t ?pt)
    :domain (and (gripper ?gr) (pourer ?o) (grasp ?o ?g) (cup ?t) (pose ?t ?pt))
    :outputs (?q ?c)
    :certified (and (holdpose ?gr ?q ?o ?g) (control ?c) (canpour ?gr ?q ?o ?g ?t ?pt ?c)))
  ; learned: a scoop with spoon ?s from container ?t at ?pt
  (:stream sample-scoop
    :inputs (?gr ?s ?g ?t ?pt)
    :domain (and (gripper ?gr) (spoon ?s) (grasp ?s ?g) (cup ?t) (pose ?t ?pt))
    :outputs (?q ?q2 ?c)
    :certified (and (holdpose ?gr ?q ?s ?g) (holdpose ?gr ?q2 ?s ?g) (control ?c)
                    (canscoop ?gr ?q ?q2 ?s ?g ?t ?pt ?c)))
  (:stream dump-control
    :inputs (?gr ?s ?g ?t ?pt)
    :domain (and (gripper ?gr) (spoon ?s) (grasp ?s ?g) (cup ?t) (pose ?t ?pt))
    :outputs (?q ?q2 ?c)
    :certified (and (holdpose ?gr ?q ?s ?g) (holdpose ?gr ?q2 ?s ?g) (control ?c)
                    (candump ?gr ?q ?q2 ?s ?g ?t ?pt ?c)))
  (:stream stir-control
    :inputs (?gr ?s ?g ?t ?pt)
    :domain (and (gripper ?gr) (stirrer ?s) (grasp ?s ?g) (cup ?t) (pose ?t ?pt))
    :outputs (?q ?q2 ?c)
    :certified (and (holdpose ?gr ?q ?s ?g) (holdpose ?gr ?q2 ?s ?g) (control ?c)
                    (canstir ?gr ?q ?q2 ?s ?g ?t ?pt ?c)))
  (:stream push-control
    :inputs (?gr ?b ?p ?p2) :domain (and (gripper ?gr) (block ?b) (pose ?b ?p) (pose ?b ?p2))
    :outputs (?q ?q2 ?c)
    :certified (and (freepose ?gr ?q) (freepose ?gr ?q2) (control ?c)
                    (canpush ?gr ?q ?q2 ?b ?p ?p2 ?c)))
  ; the pose of cup ?o standing on block ?b at ?pb
  (:stream stack-pose
    :inputs (?o ?b ?pb) :domain (and (cup ?o) (block ?b) (pose ?b ?pb))
    :outputs (?p) :certified (and (pose ?o ?p) (blocksupport ?o ?p ?b ?pb)))
  (:stream plan-motion
    :inputs (?gr ?q ?q2) :domain (and (freepose ?gr ?q) (freepose ?gr ?q2))
    :outputs (?t) :certified (and (control ?t) (motion ?gr ?q ?q2 ?t)))
  (:stream plan-motion-holding
    :inputs (?gr ?q ?o ?g ?q2) :domain (and (holdpose ?gr ?q ?o ?g) (holdpose ?gr ?q2 ?o ?g))
    :outputs (?t) :certified (and (control ?t) (motionh ?gr ?q ?o ?g ?q2 ?t)))
  ; does control ?c sweep through object ?o standing at ?p?
  (:stream test-collision
    :inputs (?c ?o ?p) :domain (and (control ?c) (pose ?o ?p))
    :certified (collision ?c ?o ?p)))
