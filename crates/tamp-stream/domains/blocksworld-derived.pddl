; Blocksworld with derived predicates: `clear` is derived (no block on top, not held) and
; `above` is the transitive closure of `on`, so goals can speak about towers. Exercises
; recursive axioms, negation in axiom bodies (stratified) and existential quantifiers.
(define (domain blocksworld-derived)
  (:requirements :typing :negative-preconditions :derived-predicates :existential-preconditions)
  (:types block)
  (:predicates (on ?x - block ?y - block) (ontable ?x - block) (holding ?x - block)
               (clear ?x - block) (above ?x - block ?y - block) (handempty))
  (:derived (clear ?x - block)
    (and (not (holding ?x)) (not (exists (?y - block) (on ?y ?x)))))
  (:derived (above ?x - block ?y - block) (on ?x ?y))
  (:derived (above ?x - block ?y - block)
    (exists (?z - block) (and (on ?x ?z) (above ?z ?y))))
  (:derived (handempty) (not (exists (?x - block) (holding ?x))))
  (:action pick-up
    :parameters (?x - block)
    :precondition (and (clear ?x) (ontable ?x) (handempty))
    :effect (and (not (ontable ?x)) (holding ?x)))
  (:action put-down
    :parameters (?x - block)
    :precondition (holding ?x)
    :effect (and (not (holding ?x)) (ontable ?x)))
  (:action stack
    :parameters (?x - block ?y - block)
    :precondition (and (holding ?x) (clear ?y) (not (= ?x ?y)))
    :effect (and (not (holding ?x)) (on ?x ?y)))
  (:action unstack
    :parameters (?x - block ?y - block)
    :precondition (and (on ?x ?y) (clear ?x) (handempty))
    :effect (and (holding ?x) (not (on ?x ?y)))))
